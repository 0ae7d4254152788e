# The environment for the other scripts on a remote GPU host without a package index: source it
# from the repository root once torch, warp-lang, mujoco and mujoco-warp are importable there.
#   . scripts/device_env.sh
# It makes this checkout importable as the installed package would be (wbpose with wbpose.robots,
# wbpose.tasks, wbpose.terrains and the shipped wbpose.policies) by copying it to $WBPOSE_PKG_DIR (default /tmp/wbpkg) and
# putting that on PYTHONPATH: without an index, `pip install -e .` cannot resolve the build.
# Outputs of the scripts go to $OUT (default ./out), created here.
pkg=${WBPOSE_PKG_DIR:-/tmp/wbpkg}
rm -rf "$pkg" && mkdir -p "$pkg"
cp -r src/wbpose "$pkg/"
for d in robots tasks terrains; do cp -r "$d" "$pkg/wbpose/$d"; done
mkdir -p "$pkg/wbpose/policies" && cp policies/*.py policies/*.pt policies/*.json "$pkg/wbpose/policies/"  # the shipped policy, as package data
export PYTHONPATH="$pkg${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
export OUT="${OUT:-$PWD/out}"
mkdir -p "$OUT"
python3 -c "import wbpose.robots, warp, mujoco_warp, torch; print('wbpose env ok, torch', torch.__version__, 'cuda', torch.cuda.is_available())"

# Lines the scripts drop from their logs: Warp's module loads and device banners.
GPU_LOG_FILTER='^Module|Warp 1|CUDA Tool|Devices|cpu"|cuda:0"|Kernel cache|/root/.cache|USDT|_warn_once|Profiler clears'

# The tests that need a GPU (CUDA graphs, the captured env step): gpu_tests <log file>.
# GPU_TESTS_K=<pytest -k expression> narrows them, e.g. to one test that has not run on a GPU yet.
gpu_tests() { timeout "${GPU_TESTS_TIMEOUT:-240}" python -m pytest -q -x tests/test_gpu.py tests/test_sim.py tests/test_ppo.py -k "${GPU_TESTS_K:-cuda or graph or test_gpu}" > "$1" 2>&1; }

# For hosts that copy back only a few files of the output folder: when $OUT holds more than
# $OUT_MAX_FILES files (default 8), fold all but the checkpoints and the warp cache into
# $OUT/logs.tar.gz, so that the checkpoints are the files that come back. OUT_MAX_FILES=0 turns
# it off. The chunk scripts call it last.
out_limit() {
  local max=${OUT_MAX_FILES:-8}
  [ "$max" -eq 0 ] && return 0
  [ "$(find "$OUT" -type f | wc -l)" -le "$max" ] && return 0
  (cd "$OUT" && find . -type f ! -name '*.pt' ! -name 'warp-cache.tar.xz' ! -name 'caches.tar.xz' \
     ! -name logs.tar.gz -print0 | tar --null -czf logs.tar.gz --remove-files -T -)
}

# Where Warp keeps its compiled kernels by default, one folder per Warp version: the scripts
# pack it into $OUT/warp-cache.tar.xz, which unpacked there on a fresh host saves the compiling.
WARP_CACHE_DIR=${WARP_CACHE_DIR:-$HOME/.cache/warp}
