# Source on the GPU machine after the devkit prefix (../shared/device/README.md):
#   . scripts/device_env.sh
# Makes this checkout importable as the installed package would be (wbpose + wbpose.robots,
# wbpose.tasks, wbpose.terrains), without pip: that machine has no registry to build from.
rm -rf /tmp/wbpkg && mkdir -p /tmp/wbpkg
cp -r src/wbpose /tmp/wbpkg/
for d in robots tasks terrains; do cp -r "$d" "/tmp/wbpkg/wbpose/$d"; done
export PYTHONPATH="/tmp/wbpkg:$PYTHONPATH" PYTHONUNBUFFERED=1
python3 -c "import wbpose.robots, warp, mujoco_warp, torch; print('wbpose env ok, torch', torch.__version__, 'cuda', torch.cuda.is_available())"
# What the scripts drop from logs (Warp's module loads, device banners), and the GPU-only tests
# (CUDA graphs), for gpu_check.sh, bench_full.sh and the session scripts: gpu_tests <log file>
# (GPU_TESTS_K=<pytest -k expression> narrows them, e.g. to one test not yet run on a GPU).
GPU_LOG_FILTER='^Module|Warp 1|CUDA Tool|Devices|cpu"|cuda:0"|Kernel cache|/root/.cache|USDT|_warn_once|Profiler clears'
gpu_tests() { timeout "${GPU_TESTS_TIMEOUT:-240}" python -m pytest -q -x tests/test_gpu.py tests/test_sim.py tests/test_ppo.py -k "${GPU_TESTS_K:-cuda or graph or test_gpu}" > "$1" 2>&1; }
# The device brings back at most 8 files from $OUT and drops the deepest first (a checkpoint
# under a/run/ was lost that way): out_limit folds every other file (logs, tables) into
# $OUT/logs.tar.gz whenever more than 8 are there (the params yaml files too: only checkpoints
# and the warp cache stay single files). Session scripts call it last.
out_limit() {
  [ "$(find "$OUT" -type f | wc -l)" -le 8 ] && return 0
  (cd "$OUT" && find . -type f ! -name '*.pt' ! -name 'warp-cache.tar.xz' \
     ! -name logs.tar.gz -print0 | tar --null -czf logs.tar.gz --remove-files -T -)
}
