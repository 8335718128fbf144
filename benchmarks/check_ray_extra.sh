#!/usr/bin/env bash
# The ray extra in a fresh venv: `pip install ".[ray]"` resolves with the CPU torch wheel and the
# project's other pins, `pip check` is clean and no nvidia-* package came in. Not part of CI (the
# default install has no Ray); run it after changing the extra:  bash benchmarks/check_ray_extra.sh
set -euo pipefail
cd "$(dirname "$0")/.."
venv=$(mktemp -d /tmp/enclose-rayextra.XXXXXX)
trap 'rm -rf "$venv"' EXIT
python3.11 -m venv "$venv"
"$venv/bin/pip" install -q ".[ray]"
"$venv/bin/pip" check
if "$venv/bin/pip" list 2>/dev/null | grep -i '^nvidia-'; then
    echo "check_ray_extra: a CUDA (nvidia-*) package came in" >&2; exit 1
fi
"$venv/bin/pip" list 2>/dev/null | grep -iE '^(ray|torch|gymnasium|numpy|pettingzoo|stable.baselines3) '
"$venv/bin/python" -c "import ray, ray.tune, ray.rllib, agents.tune; print('check_ray_extra: ok')"
