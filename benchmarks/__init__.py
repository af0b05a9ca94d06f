"""Reproducible speed measurements of quadsim-jax, with the paper's numpy/scipy approach as the peer.

`python -m benchmarks [--quick] [--out DIR]` writes `results.json` and `throughput.png`; see RESULTS.md.
"""
