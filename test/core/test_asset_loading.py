import numpy as np
import pytest
import trimesh

from aa_core.asset_loading import load_asset
from aa_core.errors import AssetError
from aa_testing import DATA, MUG_URDF


def test_mug_urdf_has_collision_pieces_and_urdf_mass(mug):
    assert mug.source_format == "urdf"
    assert len(mug.collision_parts) == 6
    assert mug.mass == pytest.approx(1.0)
    lo, hi = mug.bounds
    assert np.allclose(lo, [-0.041, -0.041, 0.0], atol=1e-3)
    assert np.allclose(hi, [0.041, 0.0806, 0.1], atol=1e-3)
    for part in mug.collision_parts:
        assert trimesh.Trimesh(part.vertices, part.faces).is_watertight


def test_same_file_same_id():
    assert load_asset(str(MUG_URDF)).asset_id == load_asset(f"file://{MUG_URDF}").asset_id


def test_missing_file_names_the_path(tmp_path):
    missing = tmp_path / "nope.obj"
    with pytest.raises(AssetError, match="not found.*nope.obj"):
        load_asset(str(missing))


def test_nan_vertices_rejected():
    # A real broken asset shipped with pybullet_data.
    with pytest.raises(AssetError, match="NaN"):
        load_asset(str(DATA / "random_urdfs" / "168" / "168.urdf"))


def test_corrupt_and_empty_files_rejected(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot><link name='a'>")
    with pytest.raises(AssetError, match="cannot parse URDF"):
        load_asset(str(bad))
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\n")
    with pytest.raises(AssetError, match="empty.obj"):
        load_asset(str(empty))


def test_millimetre_model_rejected(tmp_path):
    path = tmp_path / "big.stl"
    trimesh.creation.box(extents=(80.0, 60.0, 100.0)).export(path)   # a box "in mm"
    with pytest.raises(AssetError, match="wrong units"):
        load_asset(str(path))


def test_urdf_with_missing_mesh(tmp_path):
    urdf = tmp_path / "x.urdf"
    urdf.write_text("<robot name='x'><link name='a'><collision><geometry>"
                    "<mesh filename='gone.obj'/></geometry></collision></link></robot>")
    with pytest.raises(AssetError, match="referenced mesh not found: gone.obj"):
        load_asset(str(urdf))


def test_mesh_file_gets_density_mass(tmp_path):
    path = tmp_path / "box.obj"
    trimesh.creation.box(extents=(0.1, 0.05, 0.02)).export(path)
    asset = load_asset(str(path))
    assert asset.mass == pytest.approx(500.0 * 0.1 * 0.05 * 0.02, rel=1e-6)
    assert np.allclose(asset.center_of_mass, 0.0, atol=1e-9)
