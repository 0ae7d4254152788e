"""What train.py and play.py run (kept in the package so the installed library has them too)."""
