"""Tools, each ``python -m wbpose.tools.<name> key=value ...``:

- ``ship``: an exported policy and its evaluation into policies/ (policy.pt, policy.onnx and its JSON);
- ``logs``: training logs of several runs side by side, by iteration;
- ``compare``: two evaluations (play.py or deploy.py reports), command by command;
- ``curve``: a run's learning curve from evaluations of its checkpoints (table and plot);
- ``cache``: the kernel and reset-state caches, packed for another host or unpacked from one;
- ``workspace``: the pre-sampled arm workspace the pose-tracking task draws targets from.
"""
