"""The shipped model library (TOML files)."""
