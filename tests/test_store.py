"""The compact abstraction file: members compressed where that helps, chain nodes as lattice steps given back bitwise,
older layouts refused with one line, and compressed members that claim too much refused unread."""

from __future__ import annotations

import dataclasses
import io
import zipfile

import numpy as np
import pytest

from bmdp_mc.abstraction import FORMAT, load
from bmdp_mc.abstraction.chain import from_lattice
from bmdp_mc.cli import main
from bmdp_mc.errors import AbstractionFileError, BmdpError
from bmdp_mc.npzfile import write_archive


def test_incompressible_members_are_stored_the_others_deflated(tmp_path):
    path = tmp_path / "m.npz"
    noise = np.random.default_rng(0).random(50_000)
    with open(path, "wb") as f:
        write_archive(f, fmt="test/1", meta={}, arrays={"noise": noise, "steps": np.ones(50_000, dtype=np.int64)})
    with zipfile.ZipFile(path) as z:
        kinds = {i.filename: i.compress_type for i in z.infolist()}
    assert kinds["noise.npy"] == zipfile.ZIP_STORED and kinds["steps.npy"] == zipfile.ZIP_DEFLATED
    with np.load(path) as data:
        assert np.array_equal(data["noise"], noise) and str(data["format"]) == "test/1"


def test_members_are_compressed_and_the_nodes_are_lattice_steps(small, tmp_path):
    path = tmp_path / "a.npz"
    small.save(path)
    with zipfile.ZipFile(path) as z:
        kinds = {i.filename: i.compress_type for i in z.infolist()}
    # full-precision bounds barely compress (the upper ones of this build sit at the 10 % threshold): they
    # may be stored, read at disk speed; everything else deflated
    stored = {k for k, v in kinds.items() if v == zipfile.ZIP_STORED}
    assert stored <= {"imdp_lower.npy", "imdp_upper.npy"}
    with np.load(path) as data:
        assert str(data["format"]) == FORMAT == "bmdp_mc-abstraction/4"
        assert "chain_nodes" not in data.files
        steps = data["chain_lattice"]
        members = {k: data[k] for k in data.files}
    assert steps.dtype == np.int64 and steps.shape == small.nodes.shape
    assert (np.abs(steps[1:]).max(axis=1) <= 1).mean() > 0.8  # steps to the next node, mostly to a neighbour
    assert np.array_equal(from_lattice(np.cumsum(steps, axis=0), **small.frame), small.nodes)
    # the older layout: coordinates, uncompressed
    members["chain_nodes"] = small.nodes
    del members["chain_lattice"]
    old = io.BytesIO()
    np.savez(old, **members)
    assert path.stat().st_size < 0.6 * len(old.getvalue())
    back = load(path)
    assert back.nodes.dtype == np.float64 and np.array_equal(back.nodes, small.nodes)
    assert np.array_equal(back.policy, small.policy) and back.policy.dtype == np.int8


def test_a_file_of_the_older_layout_is_refused_with_one_line(small, tmp_path, capsys):
    path = tmp_path / "old.npz"
    small.save(path)
    with np.load(path) as data:
        members = {k: data[k] for k in data.files}
    members["format"] = np.array("bmdp_mc-abstraction/2")
    np.savez(path, **members)
    with pytest.raises(AbstractionFileError, match="older uncompressed layout.*rebuild it with: bmdp-mc abstract"):
        load(path)
    assert main(["plan", str(path), "--spec", "F goal"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "old.npz: in the older uncompressed layout" in err


def test_nodes_off_the_lattice_are_not_saved(small, tmp_path):
    moved = dataclasses.replace(small, nodes=small.nodes + 1e-9)
    with pytest.raises(BmdpError, match="off the lattice"):
        moved.save(tmp_path / "a.npz")
    assert not (tmp_path / "a.npz").exists()


def test_a_compressed_member_claiming_more_than_deflate_gives_is_refused(small, tmp_path):
    path = tmp_path / "a.npz"
    small.save(path)
    bomb = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as out:
        for info in src.infolist():
            out.writestr(info.filename, src.read(info))
        forged = next(i for i in out.filelist if i.filename == "imdp_lower.npy")
        forged.file_size = 10**13  # written into the central directory on close
    with pytest.raises(AbstractionFileError, match="imdp_lower.npy' claims 10000000000000 bytes from .* more than deflate"):
        load(bomb)


def test_lattice_points_are_the_formula_with_the_identity_rotation_bitwise():
    """Lattice points as the chain computed them when its lattice frame was a rotation (by 0)."""
    rng = np.random.default_rng(3)
    ij = np.vstack([[0, 0], [0, -5], [-7, 0], rng.integers(-10**6, 10**6, size=(5000, 2))])
    rotation = np.array([[np.cos(0.0), -np.sin(0.0)], [np.sin(0.0), np.cos(0.0)]])
    for h, origin in ((1 / np.sqrt(750), (0.0116, 0.0211)), (0.05, (-3.25, 1e-9))):
        formula = np.asarray(origin) + (ij * h) @ rotation.T
        assert np.array_equal(from_lattice(ij, h=h, origin=origin), formula)


def test_policy_files_deflate_their_integer_members_and_load_back(small, tmp_path):
    from bmdp_mc.planning import load_policy, plan

    result = plan(small, "F goal")
    path = tmp_path / "p.npz"
    result.save(path)
    with zipfile.ZipFile(path) as z:
        kinds = {i.filename: i.compress_type for i in z.infolist()}
    assert kinds["pessimistic_choice.npy"] == kinds["model_state.npy"] == zipfile.ZIP_DEFLATED
    back = load_policy(path, small)
    for which in ("pessimistic", "optimistic"):
        for k in ("choice", "lower", "upper"):
            assert np.array_equal(getattr(back.policy(which), k), getattr(result.hybrid.policy(which), k))
