"""Benchmarks of ortho-drake: ``python -m benchmarks [--quick] [--out FILE]``."""
