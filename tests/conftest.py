import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _cache_dir(tmp_path_factory):
    """Generated meshes, textures and URDFs go to a per-session folder."""
    old = os.environ.get("LIFELONG_MANIP_CACHE")
    os.environ["LIFELONG_MANIP_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    yield
    if old is None:
        os.environ.pop("LIFELONG_MANIP_CACHE", None)
    else:
        os.environ["LIFELONG_MANIP_CACHE"] = old
