"""montecarlo: tolerance grades for cycloidal drives, from an exact kinematic model.

The model is described in docs/model.md; the seed paper is Csobán (2022), J Robot Auto Res
3(3), 308–315.
"""

__version__ = "0.1.0"
