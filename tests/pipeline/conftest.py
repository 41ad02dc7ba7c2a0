"""Fixtures shared by the district tests: the benchmark's district maker and a small street."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from facadex.apps.demo import write_scene_inputs
from facadex.synthetic.street import make_street

ROOT = Path(__file__).resolve().parents[2]


def load_district_module():
    """``benchmarks/district.py`` (``make_district``, ``kill_when_stored``), imported from its file."""
    name = "facadex_bench_district"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / "district.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def district_tools():
    return load_district_module()


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    """A rendered 4-building street (512 px, oracle labels): the tile the districts repeat."""
    return write_scene_inputs(make_street(11, 4, kind="mixed"), tmp_path_factory.mktemp("street"), width=512, seed=3)
