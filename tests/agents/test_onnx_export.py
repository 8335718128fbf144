"""ONNX export (agents.models.onnx_export): for every model kind the format writes, onnxruntime's
actions equal the torch path's on 10,000 observations from real rollouts, the graph passes
onnx.checker, carries the layout and the description in its metadata and holds the time mask; a
missing onnx is one line naming the extra; the output is written atomically."""

from __future__ import annotations

import json
import sys

import numpy as np
import pytest

ort = pytest.importorskip("onnxruntime", reason="the ONNX tests need the export extra: pip install 'enclose-env[export]'")
onnx = pytest.importorskip("onnx", reason="the ONNX tests need the export extra: pip install 'enclose-env[export]'")

from onnx_models import KINDS, loaded, make_model, rollout_observations  # noqa: E402

from agents.models import onnx_export as ox  # noqa: E402
from agents.models.format import layout_version, read_description  # noqa: E402
from enclose_env.core import OBS_CLIP, OBS_FIELDS  # noqa: E402


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """kind -> (model file, loaded torch policy, ONNX file, 10,000 rollout observations)."""
    tmp = tmp_path_factory.mktemp("onnx")
    out = {}
    for kind in KINDS:
        path = make_model(kind, tmp)
        pol = loaded(path)
        onnx_path = ox.export_onnx(path, tmp / f"{kind}.onnx")
        out[kind] = (path, pol, onnx_path, rollout_observations(pol))
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_onnxruntime_actions_equal_torch_on_10000_rollout_observations(exported, kind):
    _, pol, onnx_path, obs = exported[kind]
    assert obs.shape == (10_000, len(OBS_FIELDS))
    assert len(np.unique(obs, axis=0)) > 9_000  # real, varied states, not one repeated row
    want = ox.torch_actions(pol, obs)
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {ox.INPUT_NAME: obs})[0]
    assert got.shape == (10_000, 2) and got.dtype == np.float32
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5)
    assert np.abs(want).max() > 0.5  # the actions span the range (the comparison is not of near-zeros)


@pytest.mark.parametrize("kind", KINDS)
def test_graph_passes_the_checker_and_carries_layout_and_description(exported, kind):
    path, pol, onnx_path, _ = exported[kind]
    proto = onnx.load(str(onnx_path))
    onnx.checker.check_model(proto, full_check=True)
    meta = {p.key: p.value for p in proto.metadata_props}
    assert set(meta) == set(ox.METADATA_KEYS)
    assert meta["enclose.format"] == ox.ONNX_FORMAT and meta["enclose.algorithm"] == kind
    assert json.loads(meta["enclose.observation_fields"]) == list(OBS_FIELDS)
    assert meta["enclose.observation_version"] == layout_version()
    assert float(meta["enclose.observation_clip"]) == OBS_CLIP
    scaling = json.loads(meta["enclose.action_scaling"])
    assert scaling["low"] == [-1.0, -1.0] and scaling["high"] == [1.0, 1.0]
    desc = {k: v for k, v in read_description(path).items() if k not in ("optimizers", "variables")}
    assert json.loads(meta["enclose.description"]) == desc
    masked = json.loads(meta["enclose.masked_fields"])
    assert masked == (["time_fraction"] if kind != "mlp" else [])


@pytest.mark.parametrize("kind", ["ppo", "sac"])
def test_time_mask_and_clip_are_inside_the_graph(exported, kind):
    _, _, onnx_path, obs = exported[kind]
    sess = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    x = obs[:200].copy()
    base = sess.run(None, {"observation": x})[0]
    x[:, OBS_FIELDS.index("time_fraction")] = np.linspace(-5, 5, len(x), dtype=np.float32)
    np.testing.assert_array_equal(sess.run(None, {"observation": x})[0], base)
    far = obs[:200].copy()
    far[:, 0] = 1e6  # beyond the clip: acts as the clipped value
    near = obs[:200].copy()
    near[:, 0] = OBS_CLIP
    np.testing.assert_array_equal(sess.run(None, {"observation": far})[0], sess.run(None, {"observation": near})[0])


def test_missing_onnx_is_one_line_naming_the_extra(tmp_path, monkeypatch, exported):
    monkeypatch.setitem(sys.modules, "onnx", None)  # import onnx -> ImportError
    with pytest.raises(ImportError) as err:
        ox.export_onnx(exported["mlp"][0], tmp_path / "x.onnx")
    msg = str(err.value)
    assert "\n" not in msg and "'export' extra" in msg and "enclose-env[export]" in msg
    assert not (tmp_path / "x.onnx").exists()


def test_bad_output_name_and_opset_name_the_parameter(tmp_path, exported):
    with pytest.raises(ValueError, match=r"out = .*x\.txt.* must end with \.onnx"):
        ox.export_onnx(exported["mlp"][0], tmp_path / "x.txt")
    with pytest.raises(ValueError, match=r"opset = 99 is outside the allowed range \[13, 21\]"):
        ox.export_onnx(exported["mlp"][0], tmp_path / "x.onnx", opset=99)


def test_a_failed_export_leaves_no_file(tmp_path, monkeypatch, exported):
    out = tmp_path / "p.onnx"
    out.write_bytes(b"old")

    def broken(proto, path):  # half a file, then the disk fails
        with open(path, "wb") as fh:
            fh.write(proto.SerializeToString()[:100])
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(onnx, "save_model", broken)
    with pytest.raises(OSError):
        ox.export_onnx(exported["ppo"][0], out)
    assert out.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == ["p.onnx"]
