"""A stand-in for Quanser's SDK package, for tests only (no board exists on these machines)."""
