"""`export_motion`: suffix dispatch (case-insensitive) and the user-facing errors."""

from __future__ import annotations

import bvhio
import numpy as np
import pygltflib as G
import pytest

from model import quaternion as Q
from model import skeleton as S
from model.errors import InputError
from model.motion import Motion
from motionet_cli.export import SUPPORTED_SUFFIXES, export_motion

BONES = np.array([0.11, 0.44, 0.41, 0.24, 0.26, 0.11, 0.19, 0.17, 0.29, 0.25])


def motion(T: int = 3) -> Motion:
    return Motion(bones=BONES, rotations=Q.np_qidentity((T, S.NUM_JOINTS)),
                  root_positions=np.zeros((T, 3)), contacts=np.zeros((T, 2)), fps=30.0)


def test_supported_suffixes():
    assert SUPPORTED_SUFFIXES == (".bvh", ".fbx", ".glb", ".npz")


def test_dispatch_by_suffix_case_insensitive(tmp_path):
    bvh = export_motion(motion(), tmp_path / "a.BVH", units="m")
    assert bvh == tmp_path / "a.BVH"
    parsed = bvhio.readAsBvh(str(bvh))
    assert parsed.FrameCount == 3
    # units reached the BVH writer: metres, so the left hip offset is the bone length itself
    left_hip = [j for j, _, _ in parsed.Root.layout() if j.Name == "LeftUpLeg"][0]
    assert list(left_hip.Offset)[0] == pytest.approx(BONES[0])
    glb = export_motion(motion(), tmp_path / "b.Glb")
    assert G.GLTF2().load(str(glb)).nodes[0].name == "Hips"
    npz = export_motion(motion(), tmp_path / "c.npz")
    with np.load(npz) as data:
        assert data["positions"].shape == (3, S.NUM_JOINTS, 3)
    assert (tmp_path / "c.json").exists()


@pytest.mark.parametrize("name", ["out.usd", "out", "out.bvh.txt"])
def test_unknown_suffix_names_the_path_and_lists_formats(tmp_path, name):
    target = tmp_path / name
    with pytest.raises(InputError) as info:
        export_motion(motion(), target)
    message = str(info.value)
    assert str(target) in message and info.value.path == target
    assert all(s in message for s in SUPPORTED_SUFFIXES)
    assert list(tmp_path.iterdir()) == []


def test_missing_output_folder_is_an_input_error(tmp_path):
    target = tmp_path / "nope" / "out.bvh"
    with pytest.raises(InputError, match="does not exist"):
        export_motion(motion(), target)


def test_bad_units_rejected_for_every_format(tmp_path):
    for name in ("a.bvh", "a.glb", "a.npz"):
        with pytest.raises(InputError, match="units"):
            export_motion(motion(), tmp_path / name, units="mm")
    assert list(tmp_path.iterdir()) == []
