# Sourced by the side-by-side benchmarks (bench_vs_torch.sh, web/tests/bench_vs_ort.sh), never run:
#   . native/scripts/torch_venv.sh
#   torch_venv WHO "import torch, numpy" torch numpy ...
# sets VENV=${REGEN_TORCH_VENV:-target/torch-venv} and PY=$VENV/bin/python, creating the venv and
# pip-installing the packages when the import line fails there. WHO prefixes the messages.
torch_venv() {
    local who=$1 imports=$2
    shift 2
    VENV=${REGEN_TORCH_VENV:-target/torch-venv}
    PY=$VENV/bin/python
    if ! "$PY" -c "$imports" 2>/dev/null; then
        echo "$who: installing $* into $VENV" >&2
        if [ ! -x "$PY" ] && ! python3 -m venv "$VENV"; then
            echo "$who: error: cannot create the venv $VENV" >&2
            exit 1
        fi
        if ! "$PY" -m pip install "$@" >&2; then
            echo "$who: error: pip install $* failed" >&2
            exit 1
        fi
    fi
}
