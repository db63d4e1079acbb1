"""The fast path (docs/model.md §7.2): tables of every contact fitted once per drive
(:mod:`.solver`) and the compiled kernels that evaluate a sample from them (:mod:`.kernels`).
"""
