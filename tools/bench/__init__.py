"""Benchmarks: side-by-side ratios measured in one run (`make bench`)."""
