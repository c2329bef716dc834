"""Projections between robots: KEMA (numpy/scipy) and EDN (torch)."""
