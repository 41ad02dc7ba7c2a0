/* facadex viewer: draws window.FACADEX_SCENE (see facadex/viewer/scene.py) with three.js.
   Classic script (no modules) so that an exported page opens from disk. */
(function () {
  'use strict';
  const THREE = window.THREE, OrbitControls = window.THREE_ADDONS.OrbitControls;
  const S = window.FACADEX_SCENE;
  // the report's colours (pipeline/drawing.py) for windows and doors
  const COLOURS = {wall: 0xd9d2c3, roof: 0xb5523b, ground: 0x8a8a8a, window: 0x00c8ff, door: 0xff5000, other: 0xa0a0a8};
  const LABELS = {wall: 'wall', roof: 'roof', ground: 'ground', window: 'window', door: 'door', other: 'other surface'};
  const $ = (id) => document.getElementById(id);
  const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ({'&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;'}[c]));
  const fmt = (v) => typeof v === 'number' ? String(parseFloat(v.toFixed(3))) :
    (v === null || v === undefined ? '–' : (typeof v === 'object' ? JSON.stringify(v) : String(v)));
  const plural = (n, one, many) => n + ' ' + (n === 1 ? one : many);

  function decode(b64, Type) {
    const bin = atob(b64), bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }

  // a software rasteriser (SwiftShader, llvmpipe: no GPU) draws without multisampling, which
  // costs it about 40 % of a frame
  function softwareGL() {
    try {
      const gl = document.createElement('canvas').getContext('webgl2');
      const info = gl && gl.getExtension('WEBGL_debug_renderer_info');
      const name = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : '';
      const lose = gl && gl.getExtension('WEBGL_lose_context');
      if (lose) lose.loseContext();
      return /SwiftShader|llvmpipe|software/i.test(name);
    } catch (e) {
      return false;
    }
  }
  const canvas = $('view');
  const software = softwareGL();
  const renderer = new THREE.WebGLRenderer({canvas, antialias: !software, preserveDrawingBuffer: true});
  renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0xe9eef2);
  const camera = new THREE.PerspectiveCamera(45, 1, 0.5, 20000);
  camera.up.set(0, 0, 1);
  scene.add(new THREE.HemisphereLight(0xffffff, 0x888877, 2.2));
  const sun = new THREE.DirectionalLight(0xffffff, 1.4);
  sun.position.set(0.4, -0.7, 1.0);
  scene.add(sun);
  const controls = new OrbitControls(camera, canvas);
  controls.enableDamping = false;

  // one mesh per (group, type); a triangle's item is in mesh.userData.items
  const meshes = [];
  for (const group of ['base', 'lod3', 'only']) {
    const types = (S.groups && S.groups[group]) || {};
    for (const type of Object.keys(types)) {
      const buf = types[type];
      const g = new THREE.BufferGeometry();
      g.setAttribute('position', new THREE.BufferAttribute(decode(buf.positions, Float32Array), 3));
      g.setIndex(new THREE.BufferAttribute(decode(buf.index, Uint32Array), 1));
      g.computeVertexNormals();  // vertices are shared within a surface only: flat normals
      g.computeBoundingSphere();
      const opening = type === 'window' || type === 'door';
      const m = new THREE.MeshLambertMaterial({color: COLOURS[type] || COLOURS.other, side: THREE.DoubleSide,
        polygonOffset: opening, polygonOffsetFactor: opening ? -1 : 0, polygonOffsetUnits: opening ? -1 : 0});
      const mesh = new THREE.Mesh(g, m);
      mesh.userData = {group, type, items: decode(buf.items, Uint32Array)};
      meshes.push(mesh);
      scene.add(mesh);
    }
  }
  const highlight = new THREE.Mesh(new THREE.BufferGeometry(),
    new THREE.MeshBasicMaterial({color: 0xffe000, transparent: true, opacity: 0.55, side: THREE.DoubleSide,
      depthTest: false}));
  highlight.renderOrder = 10;
  scene.add(highlight);

  let lod = 'lod3';
  function setLod(which) {
    lod = which;
    for (const m of meshes) m.visible = m.userData.group === 'only' || m.userData.group === (which === 'lod3' ? 'lod3' : 'base');
    $('lod2').classList.toggle('on', which === 'lod2');
    $('lod3').classList.toggle('on', which === 'lod3');
    select(null);
    render();
  }

  function resize() {
    const w = canvas.clientWidth, h = canvas.clientHeight;
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
  }
  function render() { renderer.render(scene, camera); }
  controls.addEventListener('change', render);
  window.addEventListener('resize', () => { resize(); render(); });

  function frame(center, radius, dir) {
    const d = dir || new THREE.Vector3(0.6, -1.0, 0.8).normalize();
    const c = new THREE.Vector3(center[0], center[1], center[2]);
    const dist = radius / Math.sin(camera.fov * Math.PI / 360) * 1.05;
    camera.position.copy(c).addScaledVector(d, dist);
    camera.near = Math.max(dist / 1000, 0.05);
    camera.far = dist * 20 + radius * 4;
    camera.updateProjectionMatrix();
    controls.target.copy(c);
    controls.update();
    render();
  }

  // the triangles of one building (or one item), for the highlight and for framing
  function trianglesOf(test) {
    const out = [];
    for (const m of meshes) {
      if (!m.visible) continue;
      const pos = m.geometry.attributes.position.array, index = m.geometry.index.array, items = m.userData.items;
      for (let t = 0; t < items.length; t++) {
        if (!test(items[t])) continue;
        for (let c = 0; c < 3; c++) { const v = index[t * 3 + c] * 3; out.push(pos[v], pos[v + 1], pos[v + 2]); }
      }
    }
    return new Float32Array(out);
  }
  function boundsOf(flat) {
    const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (let i = 0; i < flat.length; i += 3) for (let k = 0; k < 3; k++) {
      lo[k] = Math.min(lo[k], flat[i + k]); hi[k] = Math.max(hi[k], flat[i + k]);
    }
    const c = [0, 1, 2].map((k) => (lo[k] + hi[k]) / 2);
    return {center: c, radius: Math.max(Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]) / 2, 1)};
  }

  function table(rows) {
    const body = rows.filter((r) => r[1] !== undefined).map((r) => '<tr><th>' + esc(r[0]) + '</th><td>' + esc(fmt(r[1])) + '</td></tr>');
    return body.length ? '<table>' + body.join('') + '</table>' : '';
  }
  function facadeHtml(b, fid) {
    const rep = S.report && S.report.buildings[b.id] && S.report.buildings[b.id].facades[fid];
    const vals = (b.facade_values && b.facade_values[fid]) || {};
    let h = '<h3>façade ' + esc(fid) + '</h3>';
    const rows = [];
    if (rep) {
      rows.push(['status', rep.status + (rep.reason ? ' (' + rep.reason + ')' : '')]);
      if (rep.n_windows !== undefined) rows.push(['openings', plural(rep.n_windows, 'window', 'windows') + ', ' + plural(rep.n_doors || 0, 'door', 'doors')]);
      rows.push(['area m²', rep.area_m2]);
      rows.push(['views used', (rep.views || []).map((v) => v.panorama_id).join(', ') || '–']);
    }
    for (const k of Object.keys(vals)) rows.push([k.replace(/^facadex_/, ''), vals[k]]);
    if (!rep && !Object.keys(vals).length) rows.push(['status', 'not seen (no openings written for this façade)']);
    h += table(rows);
    for (const v of (rep && rep.views) || []) {
      h += '<p class="muted">' + esc(v.panorama_id) + ': ' + esc(fmt(v.distance_m)) + ' m, ' + esc(fmt(v.angle_deg)) +
        '° to the normal, view score ' + esc(fmt(v.score)) + (v.frds !== undefined ? ', FRDS ' + esc(fmt(v.frds)) : '') + '</p>';
      if (v.image_rectified) h += '<img alt="rectified façade" src="' + esc(S.report.base + v.image_rectified) + '">';
      if (v.image_panorama) h += '<img alt="panorama crop" src="' + esc(S.report.base + v.image_panorama) + '">';
    }
    return h;
  }
  function buildingHtml(b) {
    const a = b.attributes || {}, rep = S.report && S.report.buildings[b.id];
    const rows = [['status', rep ? rep.status + (rep.reason ? ' (' + rep.reason + ')' : '') : (b.lod3 ? 'LOD3 written' : 'no LOD3 geometry')]];
    for (const k of Object.keys(a)) if (k.startsWith('facadex_') && k !== 'facadex_provenance') rows.push([k.replace(/^facadex_/, ''), a[k]]);
    const prov = a.facadex_provenance || {};
    if (prov.panorama_ids) rows.push(['views used', prov.panorama_ids.join(', ')]);
    for (const k of Object.keys(a)) if (!k.startsWith('facadex_')) rows.push([k, a[k]]);
    return '<h2>building ' + esc(b.id) + '</h2>' + table(rows);
  }

  let selected = null;
  function select(itemIndex) {
    selected = itemIndex;
    if (itemIndex === null) {
      highlight.geometry.dispose();
      highlight.geometry = new THREE.BufferGeometry();
      $('info').dataset.item = '';
      return;
    }
    const it = S.items[itemIndex], b = S.buildings[it.b];
    const same = it.t === 'window' || it.t === 'door' ? (k) => k === itemIndex
      : (it.f ? (k) => S.items[k].f === it.f : (k) => S.items[k].b === it.b);
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(trianglesOf(same), 3));
    highlight.geometry.dispose();
    highlight.geometry = g;
    let h = '';
    if (it.t === 'window' || it.t === 'door') {
      h += '<h2>' + esc(it.t) + (it.a && it.a.facadex_opening_id ? ' ' + esc(it.a.facadex_opening_id) : '') + '</h2>';
      h += table(Object.keys(it.a || {}).map((k) => [k.replace(/^facadex_/, '').replace(/^score$/, 'confidence'), it.a[k]]));
    } else {
      h += '<h2>' + esc(LABELS[it.t] || it.t) + '</h2>';
    }
    if (it.f) h += facadeHtml(b, it.f);
    h += buildingHtml(b);
    $('info').innerHTML = h;
    $('info').dataset.item = String(itemIndex);
    $('info').dataset.kind = it.t;
    render();
  }

  const raycaster = new THREE.Raycaster();
  function pick(clientX, clientY) {
    const r = canvas.getBoundingClientRect();
    const p = new THREE.Vector2(((clientX - r.left) / r.width) * 2 - 1, -((clientY - r.top) / r.height) * 2 + 1);
    raycaster.setFromCamera(p, camera);
    const hits = raycaster.intersectObjects(meshes.filter((m) => m.visible), false);
    if (!hits.length) return null;
    // an opening fills its wall's hole: where both are hit at the same depth, the opening wins
    const near = hits.filter((h) => h.distance <= hits[0].distance + 0.02);
    const hit = near.find((h) => h.object.userData.type === 'window' || h.object.userData.type === 'door') || hits[0];
    return hit.object.userData.items[hit.faceIndex];
  }
  let down = null;
  canvas.addEventListener('pointerdown', (e) => { down = [e.clientX, e.clientY]; });
  canvas.addEventListener('pointerup', (e) => {
    if (!down || Math.hypot(e.clientX - down[0], e.clientY - down[1]) > 4) return;
    select(pick(e.clientX, e.clientY));
  });

  const byId = new Map(S.buildings.map((b, i) => [b.id, i]));
  function find(id) {
    const bi = byId.get(id.trim());
    if (bi === undefined) { $('msg').textContent = 'no building ' + id; return false; }
    $('msg').textContent = '';
    const flat = trianglesOf((k) => S.items[k].b === bi);
    if (flat.length) { const bb = boundsOf(flat); frame(bb.center, bb.radius); }
    // select one of its walls (the building's attributes show with it), else any surface
    const wall = S.items.findIndex((it) => it.b === bi && it.t === 'wall');
    const any = wall >= 0 ? wall : S.items.findIndex((it) => it.b === bi);
    if (any >= 0) select(any);
    return true;
  }
  $('find').addEventListener('submit', (e) => { e.preventDefault(); find($('search').value); });
  $('lod2').addEventListener('click', () => setLod('lod2'));
  $('lod3').addEventListener('click', () => setLod('lod3'));
  $('building-ids').innerHTML = S.buildings.slice(0, 5000).map((b) => '<option value="' + esc(b.id) + '">').join('');
  $('title').textContent = 'facadex · ' + S.name;
  $('legend').innerHTML = ['wall', 'roof', 'ground', 'window', 'door'].map((t) =>
    '<span style="background:#' + COLOURS[t].toString(16).padStart(6, '0') + '"></span>' + LABELS[t]).join('');
  if (S.notes && S.notes.length) $('msg').textContent = S.notes.join('; ');

  // look at the side the openings face (the street), else from the south-east
  function streetSide() {
    const n = new THREE.Vector3(), v = new THREE.Vector3();
    for (const m of meshes) {
      if (m.userData.type !== 'window' && m.userData.type !== 'door') continue;
      const nor = m.geometry.attributes.normal.array;
      for (let i = 0; i < nor.length; i += 3) n.add(v.set(nor[i], nor[i + 1], 0));
    }
    return n.length() > 0 ? n.normalize().multiplyScalar(1.0).add(new THREE.Vector3(0, 0, 0.9)).normalize() : null;
  }
  resize();
  setLod('lod3');
  frame(S.center, S.radius, streetSide());
  const fromHash = new URLSearchParams(location.hash.slice(1)).get('building');
  if (fromHash) find(fromHash);

  // for the browser tests and for scripting: what is drawn, and a view straight at an item
  window.facadexViewer = {
    ready: true,
    drawn() {
      const out = {};
      for (const m of meshes) if (m.visible) out[m.userData.type] = (out[m.userData.type] || 0) + m.userData.items.length;
      return out;
    },
    lod: () => lod,
    software,
    // ms per frame of n frames orbiting the model (each read back, so each is really drawn),
    // and ms per pick at the canvas centre
    timeFrames(n) {
      const gl = renderer.getContext(), px = new Uint8Array(4), t0 = performance.now();
      for (let i = 0; i < n; i++) {
        camera.position.sub(controls.target).applyAxisAngle(camera.up, 0.02).add(controls.target);
        controls.update();
        render();
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
      }
      const frameMs = (performance.now() - t0) / n;
      const r = canvas.getBoundingClientRect(), t1 = performance.now();
      for (let i = 0; i < 5; i++) pick(r.left + r.width / 2, r.top + r.height / 2);
      return {frame_ms: frameMs, pick_ms: (performance.now() - t1) / 5};
    },
    setLod, find, select,
    selected: () => selected,
    lookAt(itemIndex) {
      const flat = trianglesOf((k) => k === itemIndex);
      if (!flat.length) return false;
      const bb = boundsOf(flat);
      const n = new THREE.Vector3().crossVectors(new THREE.Vector3(flat[3] - flat[0], flat[4] - flat[1], flat[5] - flat[2]),
        new THREE.Vector3(flat[6] - flat[0], flat[7] - flat[1], flat[8] - flat[2])).normalize();
      const home = boundsOf(trianglesOf((k) => S.items[k].b === S.items[itemIndex].b)).center;
      const out = new THREE.Vector3(bb.center[0] - home[0], bb.center[1] - home[1], 0);
      if (n.dot(out) < 0) n.negate();
      frame(bb.center, Math.max(bb.radius * 3, 4), n);  // close: nearer than the street is wide
      return true;
    },
  };
})();
