"""What a run's numbers mean for a planner: surfaces, allowable tolerances, decisions, worst
case, views and contributions.
"""
