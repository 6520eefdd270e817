"""shadowgt's benchmark: ``python3 bench/run.py [--quick] [--out docs]``.

Modules: ``throughput`` (the paper's way against the stack and FrameRenderer),
``speed_error`` (error against the analytic reference, cost split, cost growth),
``table1`` (the paper's Table 1 on this machine). ``run`` runs them all and
writes ``docs/BENCHMARKS.md`` with its plots.
"""
