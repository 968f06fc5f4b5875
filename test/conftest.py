import pathlib
import sys

import pybullet_data
import pytest

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
DATA = pathlib.Path(pybullet_data.getDataPath())
MUG_URDF = DATA / "objects" / "mug.urdf"


@pytest.fixture(scope="session")
def mug():
    from aa_core.asset_loading import load_asset

    return load_asset(str(MUG_URDF))


@pytest.fixture(scope="session")
def panda():
    from aa_core.embodiment import load_embodiment

    return load_embodiment("franka_panda")
