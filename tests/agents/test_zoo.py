"""The policy zoo (agents.zoo.registry): every shipped entry loads with its weights' SHA-256 checked
and reruns its card's paper-scenario figures; a damaged file, an entry of an old observation layout
and an unknown name are refused in one line; the zoo stays under its size limit."""

from __future__ import annotations

import json

import pytest
from safetensors import safe_open
from safetensors.numpy import load_file, save_file

from onnx_models import make_model

from agents.models.format import META_KEY
from agents.zoo import registry as zoo

CARD = {"summary": "test entry", "training_command": "none (random weights)", "config": {"env": {}},
        "budget": "0 steps", "git_revision": "unknown", "figures": {}, "created": "2026-01-01T00:00:00+00:00"}


@pytest.mark.parametrize("name", sorted(zoo.entries()))
def test_every_entry_loads_checked_and_reruns_its_paper_scenario_figures(name):
    card = zoo.check_entry(name)
    assert set(zoo.CARD_KEYS) <= set(card) and card["name"] == name
    assert card["weights_sha256"] == zoo.weights_sha256(zoo.entry_path(name))
    assert card["training_command"].startswith(("enclose train", "enclose study")) and card["git_revision"]
    want = card["figures"]["paper_scenario"]
    got = zoo.paper_scenario_figures(zoo.zoo_policy(f"zoo:{name}"))  # as trained: residual, filter
    # one step of 2000 is 0.05 %; a different CPU's float rounding may move a boundary step or two
    assert got["time_in_fov"] == pytest.approx(want["time_in_fov"], abs=0.11)
    assert got["time_all_in_fov"] == pytest.approx(want["time_all_in_fov"], abs=0.11)
    assert got["scale_error_mean"] == pytest.approx(want["scale_error_mean"], rel=1e-3)


def test_the_zoo_holds_at_least_one_entry_and_stays_under_5_mb():
    files = list(zoo.entries().values())
    assert files, "the zoo has no entry"
    assert sum(p.stat().st_size for p in files) <= zoo.MAX_ZOO_BYTES


@pytest.fixture
def entry(tmp_path):
    model = make_model("ppo", tmp_path)
    folder = tmp_path / "zoo"
    folder.mkdir()
    return zoo.write_entry(model, "tiny", CARD, folder), folder


def test_a_written_entry_loads_and_keeps_no_optimiser_state(entry):
    path, folder = entry
    card = zoo.check_entry("tiny", folder)
    assert card["summary"] == "test entry" and len(card["weights_sha256"]) == 64
    assert zoo.load_zoo_policy("tiny", folder).algorithm == "ppo"
    assert all(k.startswith("policy/") for k in load_file(str(path)))


def _rewrite(path, tensors=None, desc=None):
    with safe_open(str(path), framework="np") as fh:
        meta = fh.metadata()
    d = json.loads(meta[META_KEY])
    save_file(tensors if tensors is not None else load_file(str(path)), str(path),
              metadata={META_KEY: json.dumps(desc(d) if desc else d)})


def test_altered_weights_are_refused(entry):
    path, folder = entry
    tensors = load_file(str(path))
    key = sorted(tensors)[0]
    tensors[key] = tensors[key] + 1e-3
    _rewrite(path, tensors=tensors)
    with pytest.raises(zoo.ZooError, match="zoo entry 'tiny': its weights hash to .* not the card's") as err:
        zoo.load_zoo_policy("tiny", folder)
    assert "\n" not in str(err.value)


def test_an_entry_of_another_observation_layout_is_refused(entry):
    path, folder = entry

    def old_layout(d):
        d["observation"]["fields"] = [*d["observation"]["fields"][:-1], "retired_field"]
        d["observation"]["version"] = "fields-000000000000"
        return d

    _rewrite(path, desc=old_layout)
    with pytest.raises(zoo.ZooError, match="zoo entry 'tiny' cannot be used by this version: .*observation layout") as err:
        zoo.load_zoo_policy("tiny", folder)
    assert "\n" not in str(err.value) and "retrain" in str(err.value)


def test_unknown_names_list_the_known_ones(entry):
    _, folder = entry
    with pytest.raises(zoo.ZooError, match=r"policy = 'zoo:nope': no zoo entry 'nope'; known: \['tiny'\]"):
        zoo.load_zoo_policy("zoo:nope", folder)
    with pytest.raises(ValueError, match="name = 'Bad Name'"):
        zoo.write_entry(zoo.entry_path("tiny", folder), "Bad Name", CARD, folder)
