"""Trained policies that ship with wbpose: <name>.pt (TorchScript) + <name>.json (metadata:
joint order, q_def, action scale, PD gains, observation layout, evaluation figures).
``python play.py`` with no arguments plays the first one found here."""
