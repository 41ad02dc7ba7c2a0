"""One synthetic street seen twice from the same positions: as panoramas and as perspective photos.

:func:`write_street_views` renders one panorama per camera spot of a
:class:`~facadex.synthetic.scene.Scene` (heading 0, so its frame is the local one) and
resamples, from that same rendering, one perspective photo per façade the spot sees
(:func:`facadex.synthetic.photo.aim_photos`). It writes what a user would bring for each —
the LOD2 model, the panorama table (canonical columns) and the photo table (Mapillary's
field names), images, oracle truth labels — plus the LOD3 truth. The two runs of
``reconstruct`` over them differ only in the camera, which is what the perspective path's
acceptance test compares.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from facadex.apps.demo import save_labels
from facadex.citymodel.lod3 import write_lod3
from facadex.geometry.perspective import RadialIntrinsics
from facadex.synthetic.photo import aim_photos, resample_photo, write_photo_table
from facadex.synthetic.render import make_metadata_table, render_panorama
from facadex.synthetic.scene import write_truth

__all__ = ["StreetViews", "write_street_views"]

#: A phone-like wide camera: 90° across the larger side, mild barrel distortion.
DEFAULT_PHOTO = RadialIntrinsics(0.5, 1024, 768, k1=-0.05, k2=0.005)


@dataclass(frozen=True)
class StreetViews:
    """Files written by :func:`write_street_views`."""

    city_model: Path
    truth: Path
    panoramas: Path
    photos: Path
    n_panoramas: int
    n_photos: int


def write_street_views(scene, folder, *, width: int = 3072, intrinsics: RadialIntrinsics = DEFAULT_PHOTO,
                       seed: int = 0, labels: bool = True, render_kwargs: dict | None = None,
                       **aim_kwargs) -> StreetViews:
    """Write a scene's panoramas (``folder/panoramas``) and photos (``folder/photos``) from one rendering.

    ``width`` is the panoramas' width; the default photo (focal 0.5 × 1024 px = 512 px per
    radian at its centre) matches a 3072 px panorama's 489 px per radian, so neither camera
    sees more detail. ``aim_kwargs`` go to :func:`~facadex.synthetic.photo.aim_photos`.
    """
    folder = Path(folder)
    (folder / "panoramas").mkdir(parents=True, exist_ok=True)
    (folder / "photos").mkdir(parents=True, exist_ok=True)
    city = write_lod3(scene.model, [], [], folder / "street.city.json")
    truth = write_truth(scene, folder / "truth.city.json")
    renders, photos = [], []
    for i, spot in enumerate(scene.cameras):
        r = render_panorama(scene, spot.position, 0.0, 0.0, 0.0, width, seed=seed + i,
                            image_id=f"{scene.kind}{scene.seed}_{spot.label or i}", **(render_kwargs or {}))
        renders.append(r)
        for k, cam in enumerate(aim_photos(scene, spot.position, intrinsics, **aim_kwargs)):
            photos.append(resample_photo(r, cam, image_id=f"{r.image_id}_photo{k}"))
    panos = make_metadata_table(scene, renders, folder / "panoramas" / "panoramas.csv", seed=seed)
    table = write_photo_table(scene, photos, folder / "photos" / "photos.csv")
    if labels:
        for r in renders:
            save_labels(r, folder / "panoramas" / f"{r.image_id}.jpg")
        for ph in photos:
            save_labels(ph, folder / "photos" / f"{ph.image_id}.jpg")
    return StreetViews(Path(city), Path(truth), Path(panos), Path(table), len(renders), len(photos))
