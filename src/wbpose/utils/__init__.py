"""Small shared helpers (quaternion math, atomic file writes)."""
