"""Code shared by the steer-by-wire units (lookup tables, CSV tables)."""
