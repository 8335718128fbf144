"""Our model file: a policy's tensors in a safetensors file whose header carries a JSON description.

SB3's ``.zip`` keeps parts of a model as cloudpickle, so loading one can run any code its author put
in it. Models are shared between people, so the project's own format holds no pickle at all:

* the tensors (the policy's ``state_dict``; for resuming also the optimisers' state and SAC's
  entropy coefficient) in one ``.safetensors`` file, a format that is a JSON header plus raw
  little-endian arrays and nothing that executes;
* the description in that header's metadata under the key ``"enclose"``: a JSON document with the
  algorithm, the observation and action spaces, the network (``net_arch``, activation, features
  extractor, by name), the normalisation, the observation layout (``OBS_FIELDS`` and its version),
  the step count and the training configuration.

Loading rebuilds the SB3 policy class from the description, with every class looked up by name in
the registries below (never imported from a name in the file), and copies the tensors in with a
strict ``load_state_dict``. ``read_description`` reads the header alone.

Reading a pickle-bearing SB3 zip needs ``trust_pickle=True`` (``--trust-pickle`` at the CLI) and
warns; without it :class:`UnsafeModelError` (a ValueError: exit 2 at the CLI) says why and what to
do instead.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor

from enclose_env import core as _core
from enclose_env.util.atomic import atomic_path
from enclose_env.util.safe_load import UnsafeDocumentError, check_zip, json_loads

FORMAT = "enclose-policy"
FORMAT_VERSION = 1
SUFFIX = ".safetensors"
#: the header key that holds the JSON description
META_KEY = "enclose"
#: a policy file larger than this is refused before it is read (ours are a few hundred KiB)
MAX_FILE_BYTES = 1 << 30
#: "mlp": a plain feed-forward actor from another engine (MlpActor; written by agents/models/mlp.py)
ALGORITHMS = ("ppo", "sac", "mlp")


class TimeMaskedExtractor(BaseFeaturesExtractor):
    """Flatten, with the ``time_fraction`` entry zeroed: the learned policy is a function of the
    physical state only, so it does not depend on the episode length it was trained with (the
    evaluation episodes may be longer). The observation still carries the time for analytic experts."""

    def __init__(self, observation_space: spaces.Box):
        super().__init__(observation_space, int(np.prod(observation_space.shape)))
        mask = torch.ones(int(np.prod(observation_space.shape)))
        mask[_core.OBS_FIELDS.index("time_fraction")] = 0.0
        self.register_buffer("mask", mask)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return torch.flatten(observations, 1) * self.mask


#: the classes a description may name, per policy keyword (nothing else can be built from a file)
ACTIVATIONS: dict[str, type[torch.nn.Module]] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU}
EXTRACTORS: dict[str, type[BaseFeaturesExtractor]] = {
    "TimeMaskedExtractor": TimeMaskedExtractor,
    "FlattenExtractor": FlattenExtractor,
}
OPTIMIZERS: dict[str, type[torch.optim.Optimizer]] = {"Adam": torch.optim.Adam, "AdamW": torch.optim.AdamW}
_CLASS_KEYS = {"activation_fn": ACTIVATIONS, "features_extractor_class": EXTRACTORS, "optimizer_class": OPTIMIZERS}


class UnsafeModelError(ValueError):
    """A model file whose loading would unpickle (run code from the file) was refused."""


class ModelFileError(ValueError):
    """A model file that is not a valid policy file of ours (or not one this version can use)."""


# ---------------------------------------------------------------------------------------- encode
def _policy_class(algo: str):
    if algo == "ppo":
        from stable_baselines3.common.policies import ActorCriticPolicy

        return ActorCriticPolicy
    from stable_baselines3.sac.policies import SACPolicy

    return SACPolicy


def _json_native(value: Any, where: str) -> Any:
    try:
        return json.loads(json.dumps(value, allow_nan=False))
    except (TypeError, ValueError):
        raise ModelFileError(f"{where} = {value!r} cannot be written to a model description (not plain JSON)") from None


def plain_json(value: Any) -> Any:
    """A record for a description: dicts, lists and finite numbers as they are; anything else (a
    non-finite float, a date from YAML, an object) as its text, so the record never fails to write."""
    if isinstance(value, dict):
        return {str(k): plain_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_json(v) for v in value]
    if value is None or isinstance(value, (bool, int, str)):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else repr(value)
    return str(value)


def encode_policy_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` -> plain JSON (classes by their registry name)."""
    out: dict[str, Any] = {}
    for key, val in kwargs.items():
        if key in _CLASS_KEYS:
            names = [n for n, c in _CLASS_KEYS[key].items() if c is val]
            if not names:
                raise ModelFileError(
                    f"policy_kwargs.{key} = {val!r} has no name in the model format; known: {sorted(_CLASS_KEYS[key])}"
                )
            out[key] = names[0]
        else:
            out[key] = _json_native(val, f"policy_kwargs.{key}")
    return out


def decode_policy_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`encode_policy_kwargs`; unknown class names raise :class:`ModelFileError`."""
    out = dict(kwargs)
    for key, table in _CLASS_KEYS.items():
        if key in out:
            if out[key] not in table:
                raise ModelFileError(f"policy_kwargs.{key} = {out[key]!r} is not one of {sorted(table)}")
            out[key] = table[out[key]]
    return out


def _space_json(space: spaces.Space) -> dict[str, Any]:
    if not isinstance(space, spaces.Box):
        raise ModelFileError(f"space {space!r} is not a Box; the model format stores Box spaces only")
    return {
        "type": "Box",
        "shape": list(space.shape),
        "dtype": str(space.dtype),
        "low": np.asarray(space.low, dtype=np.float64).ravel().tolist(),
        "high": np.asarray(space.high, dtype=np.float64).ravel().tolist(),
    }


def _space_from_json(d: dict[str, Any], where: str) -> spaces.Box:
    try:
        if d["type"] != "Box" or d["dtype"] not in ("float32", "float64"):
            raise ValueError
        shape = tuple(int(s) for s in d["shape"])
        low = np.asarray(d["low"], dtype=d["dtype"]).reshape(shape)
        high = np.asarray(d["high"], dtype=d["dtype"]).reshape(shape)
    except (KeyError, TypeError, ValueError):
        raise ModelFileError(f"{where} = {d!r} is not a Box description (type, shape, dtype float32, low, high)") from None
    return spaces.Box(low, high, shape, dtype=np.dtype(d["dtype"]))


def layout_version() -> str:
    """The version of the observation layout: the core's ``OBS_VERSION`` where it defines one, else a
    digest of ``OBS_FIELDS`` (it changes whenever a field is added, removed or moved)."""
    import hashlib

    v = getattr(_core, "OBS_VERSION", None)
    return str(v) if v is not None else "fields-" + hashlib.sha256(",".join(_core.OBS_FIELDS).encode()).hexdigest()[:12]


def _preview_fields(k: int) -> list[str]:
    return [f"preview_{q}_{j}" for j in range(1, k + 1) for q in ("v", "omega")]


def observation_layout(width: int | None = None) -> dict[str, Any]:
    """The observation layout this package produces for observations of ``width`` entries (default
    ``OBS_FIELDS`` alone; wider ones carry the target preview, two fields per step). Recorded in,
    and checked against, model files."""
    base = list(_core.OBS_FIELDS)
    width = len(base) if width is None else int(width)
    k, rest = divmod(width - len(base), 2)
    fields = base + _preview_fields(k) if k >= 0 and rest == 0 else None
    return {"fields": fields, "version": layout_version(), "clip": float(_core.OBS_CLIP)}


def _state_tensors(prefix: str, sd: dict[str, torch.Tensor], tensors: dict[str, torch.Tensor]) -> None:
    for k, v in sd.items():
        # clone: safetensors refuses tensors that share memory (a shared features extractor)
        tensors[f"{prefix}{k}"] = v.detach().to("cpu").clone().contiguous()


def _optimizer_entry(name: str, sd: dict[str, Any], tensors: dict[str, torch.Tensor]) -> dict[str, Any]:
    """Optimiser state_dict -> its tensors under ``optimizer/<name>/<param>/<key>`` + JSON for the rest."""
    state_json: dict[str, dict[str, Any]] = {}
    for pid, st in sd["state"].items():
        entry: dict[str, Any] = {}
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"optimizer/{name}/{pid}/{k}"] = v.detach().to("cpu").clone().contiguous()
                entry[k] = {"tensor": f"optimizer/{name}/{pid}/{k}"}
            else:
                entry[k] = {"value": _json_native(v, f"optimizer {name} state {k}")}
        state_json[str(pid)] = entry
    groups = [_json_native(g, f"optimizer {name} param_groups") for g in sd["param_groups"]]
    return {"state": state_json, "param_groups": groups}


def _optimizer_state(entry: dict[str, Any], tensors: dict[str, torch.Tensor]) -> dict[str, Any]:
    state = {}
    for pid, st in entry["state"].items():
        state[int(pid)] = {k: tensors[v["tensor"]] if "tensor" in v else v["value"] for k, v in st.items()}
    groups = []
    for g in entry["param_groups"]:
        g = dict(g)
        if "betas" in g:
            g["betas"] = tuple(g["betas"])
        groups.append(g)
    return {"state": state, "param_groups": groups}


def _attr(obj: Any, dotted: str) -> Any:
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def target_observation_layout(width: int) -> dict[str, Any]:
    """The layout of the evasive target agent's observation (``enclose_env.evader``) of ``width``
    entries (5 per robot + 3); recorded in a target policy's file (``"agent": "target"``)."""
    from enclose_env.evader import TARGET_ROBOT_FIELDS, TARGET_TAIL_FIELDS, target_observation_fields

    n, rest = divmod(int(width) - len(TARGET_TAIL_FIELDS), len(TARGET_ROBOT_FIELDS))
    fields = list(target_observation_fields(n)) if n >= 1 and rest == 0 else None
    return {"fields": fields, "version": "target-1", "clip": float(_core.OBS_CLIP)}


def describe_model(model: Any, config: dict[str, Any] | None = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The JSON description of an SB3 PPO/SAC ``model`` (see the module docstring)."""
    from stable_baselines3 import PPO, SAC

    if isinstance(model, PPO):
        algo = "ppo"
    elif isinstance(model, SAC):
        algo = "sac"
    else:
        raise ModelFileError(f"model {type(model).__name__} is not PPO or SAC")
    kwargs = dict(model.policy_kwargs)
    if algo == "ppo":
        kwargs.setdefault("use_sde", bool(model.use_sde))
    masked = isinstance(getattr(model.policy, "features_extractor", None), TimeMaskedExtractor) or (
        algo == "sac" and isinstance(model.policy.actor.features_extractor, TimeMaskedExtractor)
    )
    import stable_baselines3

    return {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "algorithm": algo,
        "policy_class": _policy_class(algo).__name__,
        "policy_kwargs": encode_policy_kwargs(kwargs),
        "observation_space": _space_json(model.observation_space),
        "action_space": _space_json(model.action_space),
        "observation": observation_layout(int(np.prod(model.observation_space.shape))),
        "normalisation": {
            "observation": "none beyond the env's own: every entry is scaled as OBS_FIELDS documents and clipped"
            " to [-clip, clip]; no running statistics",
            "masked_fields": ["time_fraction"] if masked else [],
            "action": "[-1, 1] per entry: v / max_speed and omega / max_turn_rate of the env configuration",
        },
        "num_timesteps": int(model.num_timesteps),
        "n_updates": int(getattr(model, "_n_updates", 0)),
        "training": plain_json(config or {}),
        "versions": {"torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__},
        **(_json_native(extra, "extra") if extra else {}),
    }


def policy_path(path: str | os.PathLike) -> Path:
    """A run directory -> its ``model.safetensors``; a ``.zip`` -> the ``.safetensors`` beside it."""
    p = Path(path)
    if p.is_dir():
        return p / f"model{SUFFIX}"
    return p.with_suffix(SUFFIX) if p.suffix == ".zip" else p


def save_policy(
    model: Any,
    path: str | os.PathLike,
    config: dict[str, Any] | None = None,
    include_optimizer: bool = True,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write ``model`` (SB3 PPO or SAC) in our format to ``path`` atomically; returns the file.

    ``path``: a ``.safetensors`` file, or a folder (-> ``folder/model.safetensors``).
    ``include_optimizer``: also the optimisers' state (and SAC's entropy coefficient), what
    ``enclose train --resume`` needs; the policy alone is enough for prediction.
    """
    from safetensors.torch import save_file

    p = Path(path)
    if p.is_dir() or p.suffix == "":
        p = p / f"model{SUFFIX}"
    if p.suffix != SUFFIX:
        raise ModelFileError(f"path = {str(path)!r} must end in {SUFFIX} (or be a folder)")
    desc = describe_model(model, config, extra)
    tensors: dict[str, torch.Tensor] = {}
    _state_tensors("policy/", model.policy.state_dict(), tensors)
    if include_optimizer:
        state_dicts, variables = model._get_torch_save_params()
        desc["optimizers"] = {
            name: _optimizer_entry(name, _attr(model, name).state_dict(), tensors)
            for name in state_dicts
            if name != "policy"
        }
        for name in variables:
            tensors[f"variable/{name}"] = _attr(model, name).detach().to("cpu").clone().contiguous()
        desc["variables"] = list(variables)
    with atomic_path(p, suffix=SUFFIX) as tmp:
        save_file(tensors, str(tmp), metadata={META_KEY: json.dumps(desc, allow_nan=False)})
    return p


# ---------------------------------------------------------------------------------------- mlp
class MlpActor(torch.nn.Module):
    """Linear layers of ``sizes`` with ``activation`` between them; ``predict`` as SB3's policy."""

    def __init__(self, sizes: list[int], activation: str, action_dim: int):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ModelFileError(f"network.activation = {activation!r} is not one of {sorted(ACTIVATIONS)}")
        if len(sizes) < 2 or any(int(s) < 1 for s in sizes) or int(sizes[-1]) < action_dim:
            raise ModelFileError(f"network.sizes = {sizes!r} must be >= 2 positive sizes ending in >= {action_dim}")
        layers: list[torch.nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(torch.nn.Linear(int(a), int(b)))
            if i < len(sizes) - 2:
                layers.append(ACTIVATIONS[activation]())
        self.net = torch.nn.Sequential(*layers)
        self.action_dim = int(action_dim)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(obs)[..., : self.action_dim])

    def set_training_mode(self, mode: bool) -> None:
        self.train(mode)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        # the exported actor is the deterministic (mode) action; a stochastic one is not stored
        with torch.no_grad():
            act = self(torch.as_tensor(np.asarray(observation, dtype=np.float32)))
        return act.numpy(), state


def _build_mlp(desc: dict[str, Any]) -> MlpActor:
    net = desc.get("network") or {}
    act_space = desc.get("action_space", {}).get("shape", [2])
    obs_width = int(np.prod(desc.get("observation_space", {}).get("shape", [0])))
    if not isinstance(net.get("sizes"), list) or not net["sizes"] or net["sizes"][0] != obs_width:
        raise ModelFileError(f"network.sizes = {net.get('sizes')!r} must start with the observation width {obs_width}")
    try:
        return MlpActor(list(net["sizes"]), str(net["activation"]), int(np.prod(act_space)))
    except (KeyError, TypeError, ValueError) as exc:
        raise ModelFileError(f"network = {net!r} does not build an mlp actor: {exc}") from None


# ---------------------------------------------------------------------------------------- decode
#: bounds of a described network: widths of a layer, layers of a net, critics of SAC, entries of a space
MAX_LAYER_WIDTH = 65536
MAX_LAYERS = 32
MAX_CRITICS = 16
MAX_SPACE_SIZE = 1 << 16
#: the policy_kwargs a description may carry, with the check of each value (anything else is refused)
_BOOL_KW = ("share_features_extractor", "ortho_init", "normalize_images", "squash_output", "use_sde",
            "use_expln", "full_std")
_NUMBER_KW = ("log_std_init", "clip_mean")
_FLOAT_DTYPES = ("F16", "BF16", "F32", "F64")


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _layers(value: Any, where: str) -> list[int]:
    if (not isinstance(value, list) or len(value) > MAX_LAYERS
            or not all(_is_int(w) and 1 <= w <= MAX_LAYER_WIDTH for w in value)):
        raise ModelFileError(f"{where} = {value!r:.120} must be a list of at most {MAX_LAYERS} layer widths, each an "
                             f"integer in [1, {MAX_LAYER_WIDTH}]")
    return list(value)


def _plain_value(value: Any) -> bool:
    """A JSON scalar (finite), or a list of them."""
    if isinstance(value, list):
        return len(value) <= 64 and all(_plain_value(v) and not isinstance(v, list) for v in value)
    return value is None or isinstance(value, (bool, str)) or _is_number(value)


def check_policy_kwargs(kwargs: Any, where: str) -> None:
    """ModelFileError (one line, naming the key) unless ``kwargs`` is a description's policy_kwargs: a
    mapping of the keys SB3 policies take, each of its type, net_arch within MAX_LAYERS x MAX_LAYER_WIDTH."""
    if not isinstance(kwargs, dict):
        raise ModelFileError(f"{where}: policy_kwargs = {kwargs!r:.120} must be a mapping")
    for key, val in kwargs.items():
        at = f"{where}: policy_kwargs.{key}"
        if key == "net_arch":
            if isinstance(val, dict):
                bad = sorted(set(val) - {"pi", "vf", "qf"})
                if bad:
                    raise ModelFileError(f"{at} has unknown key(s) {bad}; known: ['pi', 'qf', 'vf']")
                for k, v in val.items():
                    _layers(v, f"{at}.{k}")
            else:
                _layers(val, at)
        elif key in _CLASS_KEYS:
            if not isinstance(val, str) or val not in _CLASS_KEYS[key]:
                raise ModelFileError(f"{at} = {val!r:.120} is not one of {sorted(_CLASS_KEYS[key])}")
        elif key in _BOOL_KW:
            if not isinstance(val, bool):
                raise ModelFileError(f"{at} = {val!r:.120} must be true or false")
        elif key in _NUMBER_KW:
            if not _is_number(val) or abs(val) > 1e6:
                raise ModelFileError(f"{at} = {val!r:.120} must be a finite number in [-1e6, 1e6]")
        elif key == "n_critics":
            if not _is_int(val) or not 1 <= val <= MAX_CRITICS:
                raise ModelFileError(f"{at} = {val!r:.120} must be an integer in [1, {MAX_CRITICS}]")
        elif key in ("optimizer_kwargs", "features_extractor_kwargs"):
            if not isinstance(val, dict) or len(val) > 64 or not all(isinstance(k, str) and _plain_value(v)
                                                                    for k, v in val.items()):
                raise ModelFileError(f"{at} = {val!r:.120} must be a mapping of plain values")
        else:
            raise ModelFileError(f"{at} is not a policy keyword this format knows")


def _space_size(d: Any, where: str) -> int:
    shape = d.get("shape") if isinstance(d, dict) else None
    if (not isinstance(d, dict) or not isinstance(shape, list) or not 1 <= len(shape) <= 4
            or not all(_is_int(x) and x >= 1 for x in shape) or math.prod(shape) > MAX_SPACE_SIZE):
        raise ModelFileError(f"{where} = {d!r:.120} must be a Box description with a shape of 1 to 4 positive sizes "
                             f"(at most {MAX_SPACE_SIZE} entries)")
    for k in ("low", "high"):
        v = d.get(k)
        if not isinstance(v, list) or len(v) != math.prod(shape) or not all(_is_number(x) for x in v):
            raise ModelFileError(f"{where}.{k} must be a list of {math.prod(shape)} finite numbers")
    return math.prod(shape)


def check_description_types(desc: dict[str, Any], where: str) -> None:
    """ModelFileError (one line) unless every field of a description that loading uses has its type:
    the spaces, the observation record, policy_kwargs (ppo, sac) or network (mlp), the step counts and
    the optimiser records. Runs before anything is built from the description."""
    _space_size(desc.get("observation_space"), f"{where}: observation_space")
    _space_size(desc.get("action_space"), f"{where}: action_space")
    rec = desc.get("observation", {})
    if not isinstance(rec, dict) or not isinstance(rec.get("fields", []), (list, type(None))):
        raise ModelFileError(f"{where}: observation = {rec!r:.120} must be a mapping with a list of fields")
    if desc.get("agent", "robots") not in ("robots", "target"):
        raise ModelFileError(f"{where}: agent = {desc.get('agent')!r:.80} is not one of ['robots', 'target']")
    for key in ("num_timesteps", "n_updates"):
        if key in desc and not (_is_int(desc[key]) and 0 <= desc[key] <= 10**15):
            raise ModelFileError(f"{where}: {key} = {desc[key]!r:.80} must be an integer in [0, 1e15]")
    if desc["algorithm"] == "mlp":
        net = desc.get("network")
        if not isinstance(net, dict) or not isinstance(net.get("activation"), str):
            raise ModelFileError(f"{where}: network = {net!r:.120} must be a mapping with sizes and an activation")
        _layers(net.get("sizes"), f"{where}: network.sizes")
    else:
        check_policy_kwargs(desc.get("policy_kwargs", {}), where)
    if "optimizers" in desc and not (isinstance(desc["optimizers"], dict)
                                     and all(isinstance(v, dict) for v in desc["optimizers"].values())):
        raise ModelFileError(f"{where}: optimizers must be a mapping of optimiser records")
    if "variables" in desc and not (isinstance(desc["variables"], list) and all(isinstance(v, str) for v in desc["variables"])):
        raise ModelFileError(f"{where}: variables must be a list of names")


def _dense(sizes: list[int]) -> int:
    """Weights and biases of Linear layers sizes[0] -> sizes[1] -> ..."""
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))


def described_parameters(desc: dict[str, Any]) -> int:
    """A lower bound of the parameter count of the network a (type-checked) description builds: the
    Linear layers of its nets (PPO: pi and vf; SAC: the actor, and every critic with its target copy;
    mlp: its sizes). Every one of them is in the policy's state_dict, so a file whose policy tensors
    hold fewer values cannot be the described network."""
    n_obs = math.prod(desc["observation_space"]["shape"])
    n_act = math.prod(desc["action_space"]["shape"])
    if desc["algorithm"] == "mlp":
        return _dense(desc["network"]["sizes"])
    kw = desc.get("policy_kwargs", {})
    arch = kw.get("net_arch", [64, 64] if desc["algorithm"] == "ppo" else [256, 256])
    if desc["algorithm"] == "ppo":
        pi, vf = (arch.get("pi", []), arch.get("vf", [])) if isinstance(arch, dict) else (arch, arch)
        return _dense([n_obs, *pi, n_act]) + _dense([n_obs, *vf, 1])
    pi, qf = (arch.get("pi", []), arch.get("qf", [])) if isinstance(arch, dict) else (arch, arch)
    return _dense([n_obs, *pi, n_act]) + 2 * kw.get("n_critics", 2) * _dense([n_obs + n_act, *qf, 1])


def _tensor_table(p: Path) -> dict[str, tuple[str, list[int]]]:
    """name -> (dtype, shape) of every tensor of a safetensors file, from its header alone."""
    from safetensors import SafetensorError, safe_open

    try:
        with safe_open(str(p), framework="pt") as fh:
            return {k: (fh.get_slice(k).get_dtype(), list(fh.get_slice(k).get_shape())) for k in fh.keys()}
    except (SafetensorError, OSError, ValueError) as exc:
        raise ModelFileError(f"model file {str(p)!r} is not a safetensors file: {exc}") from None


def check_tensors(desc: dict[str, Any], p: Path) -> None:
    """Before anything is built: the file's policy tensors (names, dtypes, shapes from the safetensors
    header) must be floating point and hold at least the :func:`described_parameters` the description
    asks for, and building that network must fit the memory budget (about 3 x 4 bytes a parameter:
    the weights, their initialisation and the copy loaded from the file)."""
    from enclose_env.util.budget import check_memory

    table = _tensor_table(p)
    policy = {k: v for k, v in table.items() if k.startswith("policy/")}
    bad = [(k, dt) for k, (dt, _) in policy.items() if dt not in _FLOAT_DTYPES]
    if bad:
        raise ModelFileError(f"model file {str(p)!r}: tensor {bad[0][0]!r} has dtype {bad[0][1]}, not floating point")
    held = sum(math.prod(shape) for _, shape in policy.values())
    need = described_parameters(desc)
    if need > held:
        raise ModelFileError(
            f"model file {str(p)!r}: its description builds a network of at least {need} parameters, but the file "
            f"holds {held} policy values; the description does not match the tensors"
        )
    check_memory(f"the policy of {str(p)!r}", 12.0 * max(need, held), {"parameters": max(need, held)})


def _check_size(p: Path) -> None:
    size = p.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ModelFileError(f"model file {str(p)!r} is {size} bytes, over the {MAX_FILE_BYTES}-byte limit of a policy file")


def read_description(path: str | os.PathLike, agent: str = "robots") -> dict[str, Any]:
    """The JSON description of a policy file (its header only; no tensor is read). ``agent``: which
    side the file must be a policy of, "robots" or "target" (the evasive target agent)."""
    from safetensors import SafetensorError, safe_open

    p = policy_path(path)
    if not p.is_file():
        raise FileNotFoundError(f"policy = {str(path)!r}: no such model file ({p})")
    _check_size(p)
    try:
        with safe_open(str(p), framework="pt") as fh:
            meta = fh.metadata() or {}
    except (SafetensorError, OSError, ValueError) as exc:
        raise ModelFileError(f"model file {str(p)!r} is not a safetensors file: {exc}") from None
    try:
        desc = json_loads(meta[META_KEY], f"model file {str(p)!r} description", allow_nan=False)
    except UnsafeDocumentError as exc:
        raise ModelFileError(str(exc)) from None
    except (KeyError, ValueError):
        raise ModelFileError(f"model file {str(p)!r} has no '{META_KEY}' description in its header") from None
    if not isinstance(desc, dict) or desc.get("format") != FORMAT:
        raise ModelFileError(f"model file {str(p)!r} is not an {FORMAT} file")
    if desc.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"model file {str(p)!r} has format_version {desc.get('format_version')!r}; this version reads {FORMAT_VERSION}"
        )
    if desc.get("algorithm") not in ALGORITHMS:
        raise ModelFileError(f"model file {str(p)!r}: algorithm {desc.get('algorithm')!r} is not one of {list(ALGORITHMS)}")
    check_description_types(desc, f"model file {str(p)!r}")
    rec = desc.get("observation") or {}
    width = desc.get("observation_space", {}).get("shape", [0])
    n_obs = int(np.prod(width)) if isinstance(width, list) and width else 0
    side = desc.get("agent", "robots")
    if side != agent:
        raise ModelFileError(f"model file {str(p)!r} is a policy of the {side}, not of the {agent}")
    if side == "target":  # a policy of the evasive target agent
        layout = target_observation_layout(n_obs)
        if rec.get("fields") != layout["fields"] or layout["fields"] is None:
            raise ModelFileError(
                f"model file {str(p)!r} is a target policy for fields {rec.get('fields')}, but this package's target "
                f"agent observes {layout['fields']}; retrain the policy on this version"
            )
        return desc
    layout = observation_layout(n_obs)
    if rec.get("fields") != layout["fields"] or layout["fields"] is None:
        raise ModelFileError(
            f"model file {str(p)!r} was trained on observation layout version {rec.get('version')!r} with fields "
            f"{rec.get('fields')}, but this package produces version {layout['version']!r} with "
            f"{list(_core.OBS_FIELDS)} (+ 2 preview fields per preview step); retrain the policy on this version"
        )
    return desc


def _read_tensors(p: Path) -> dict[str, torch.Tensor]:
    from safetensors.torch import load_file

    return load_file(str(p), device="cpu")


def build_policy(desc: dict[str, Any], device: str = "cpu"):
    """The SB3 policy object a description describes, with fresh weights."""
    if desc["algorithm"] == "mlp":
        return _build_mlp(desc).to(device)
    obs_space = _space_from_json(desc["observation_space"], "observation_space")
    act_space = _space_from_json(desc["action_space"], "action_space")
    kwargs = decode_policy_kwargs(desc.get("policy_kwargs", {}))
    try:
        policy = _policy_class(desc["algorithm"])(obs_space, act_space, lambda _: 0.0, **kwargs)
    except (TypeError, ValueError, KeyError) as exc:
        raise ModelFileError(f"policy_kwargs = {desc.get('policy_kwargs')!r} do not build a policy: {exc}") from None
    return policy.to(device)


def _policy_state(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k[len("policy/") :]: v for k, v in tensors.items() if k.startswith("policy/")}


def _load_state(module: torch.nn.Module, state: dict[str, torch.Tensor], where: str) -> None:
    try:
        module.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "state mismatch"
        raise ModelFileError(f"model file {where!r}: its tensors do not fit the described network ({first})") from None


class LoadedPolicy:
    """A policy read from our format: ``predict(obs)`` as SB3's ``model.predict`` (deterministic by
    default, actions clipped to [-1, 1]), and ``reset`` (a no-op) for the policy protocol."""

    def __init__(self, policy, description: dict[str, Any], path: Path, deterministic: bool = True):
        self.policy = policy
        self.description = description
        self.path = path
        self.deterministic = deterministic
        self.num_timesteps = int(description.get("num_timesteps", 0))
        self.algorithm = description["algorithm"]

    def reset(self, core=None, env_mask=None) -> None:
        return None

    def predict(self, observation, state=None, episode_start=None, deterministic: bool | None = None):
        det = self.deterministic if deterministic is None else deterministic
        act, state = self.policy.predict(np.asarray(observation, dtype=np.float32), state, episode_start, det)
        return np.clip(np.asarray(act, dtype=np.float32), -1.0, 1.0), state


def load_policy(path: str | os.PathLike, device: str = "cpu", deterministic: bool = True,
                agent: str = "robots") -> LoadedPolicy:
    """Read a policy file of ours (or a run directory's ``model.safetensors``) without unpickling;
    ``agent`` as in :func:`read_description`."""
    desc = read_description(path, agent)
    p = policy_path(path)
    check_tensors(desc, p)  # the header's network against the file's tensors and the budget, before building
    policy = build_policy(desc, device)
    _load_state(policy, _policy_state(_read_tensors(p)), str(p))
    policy.set_training_mode(False)
    return LoadedPolicy(policy, desc, p, deterministic)


def load_into(model: Any, path: str | os.PathLike) -> dict[str, Any]:
    """Copy a policy file's weights, optimiser state and step count into a freshly built SB3 ``model``
    (for resuming); the file must have been saved with ``include_optimizer=True``. Returns the
    description."""
    desc = read_description(path)
    p = policy_path(path)
    mine = describe_model(model)
    for key in ("algorithm", "policy_kwargs", "observation_space", "action_space"):
        if desc.get(key) != mine[key]:
            raise ModelFileError(
                f"model file {str(p)!r} has {key} = {desc.get(key)!r}, but the run's configuration builds {mine[key]!r}"
            )
    if "optimizers" not in desc:
        raise ModelFileError(f"model file {str(p)!r} holds no optimiser state (saved for prediction only); it cannot resume training")
    check_tensors(desc, p)
    tensors = _read_tensors(p)
    params: dict[str, Any] = {"policy": _policy_state(tensors)}
    try:
        for name, entry in desc["optimizers"].items():
            params[name] = _optimizer_state(entry, tensors)
        state_dicts, variables = model._get_torch_save_params()
        if set(desc["optimizers"]) | {"policy"} != set(state_dicts) or list(desc.get("variables", [])) != list(variables):
            raise KeyError("optimizers")
        _load_state(model.policy, params["policy"], str(p))
        for name in state_dicts:
            if name != "policy":
                _attr(model, name).load_state_dict(params[name])
        with torch.no_grad():
            for name in variables:
                _attr(model, name).copy_(tensors[f"variable/{name}"])
    except (KeyError, ValueError, RuntimeError) as exc:
        raise ModelFileError(f"model file {str(p)!r}: optimiser state does not fit the model ({exc})") from None
    model.num_timesteps = int(desc["num_timesteps"])
    model._n_updates = int(desc.get("n_updates", 0))
    return desc


# ---------------------------------------------------------------------------------------- SB3 zips
def _pickle_message(path: Path) -> str:
    ours = path.with_suffix(SUFFIX)
    alt = (
        f"load {ours} instead (the same model in the project's pickle-free format)"
        if ours.is_file()
        else "load a .safetensors model file (the project's pickle-free format, written by enclose train)"
    )
    return (
        f"refusing to load {str(path)!r}: an SB3 .zip stores parts of the model as pickle, and loading it can run "
        f"code from the file; {alt}, or pass --trust-pickle (trust_pickle=True in Python) if you trust the file"
    )


def require_trust(path: str | os.PathLike, trust_pickle: bool) -> None:
    """Refuse (``UnsafeModelError``) a pickle-bearing file unless trusted; warn when trusted."""
    p = Path(path)
    if not trust_pickle:
        raise UnsafeModelError(_pickle_message(p))
    warnings.warn(
        f"loading {str(p)!r} with pickle (trusted by --trust-pickle / trust_pickle=True): it can run code from the file",
        UserWarning,
        stacklevel=3,
    )


def load_sb3_zip(path: str | os.PathLike, algo: str, trust_pickle: bool = False, **kwargs: Any):
    """``PPO.load`` / ``SAC.load`` of an SB3 zip, only with ``trust_pickle=True`` (it warns)."""
    from stable_baselines3 import PPO, SAC

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"model = {str(path)!r}: no such model file")
    cls = {"ppo": PPO, "sac": SAC}.get(algo)
    if cls is None:
        raise ValueError(f"algo = {algo!r} is not one of {list(ALGORITHMS)}")
    require_trust(p, trust_pickle)
    check_sb3_zip(p)
    return cls.load(p, **kwargs)


def check_sb3_zip(path: str | os.PathLike) -> None:
    """Refuse (UnsafeDocumentError, one line) an SB3 zip whose members' declared sizes, read from the
    zip's directory before anything is inflated, exceed MAX_FILE_BYTES or the memory budget."""
    check_zip(path, "SB3 zip", MAX_FILE_BYTES)
