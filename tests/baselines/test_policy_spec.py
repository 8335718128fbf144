"""The policy-string grammar (baselines.policy_spec): ``zoo:<name>`` is its own kind, left to the
learning layer to load; the other kinds parse as before."""

import pytest

from baselines.policy_spec import make_analytic_policy, parse_policy_spec


def test_zoo_names_parse_to_their_own_kind():
    spec = parse_policy_spec(" zoo:ppo-warm-3m ")
    assert (spec.kind, spec.name, spec.path) == ("zoo", "ppo-warm-3m", None)
    assert parse_policy_spec("runs/a/model.safetensors").kind == "model"
    assert parse_policy_spec("expert:constant-scale").strategy == "constant-scale"


def test_an_empty_zoo_name_is_one_line():
    with pytest.raises(ValueError, match=r"policy = 'zoo:' must name a zoo entry: 'zoo:<name>'"):
        parse_policy_spec("zoo:")


def test_analytic_policies_refuse_a_zoo_entry():
    with pytest.raises(ValueError, match="is a trained model; the learning layer loads it"):
        make_analytic_policy("zoo:anything")
