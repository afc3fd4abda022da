"""Benchmarks behind `mvp bench ...`: figures are printed and written, never asserted."""
