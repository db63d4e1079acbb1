"""Numerical kernels both solvers share: safeguarded Newton and golden-section steps, and
threads over compiled kernels.
"""
