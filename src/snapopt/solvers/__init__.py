"""Solver backends and the registry that maps names to them."""
