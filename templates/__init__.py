"""HTML templates of the reports (installed as ``montecarlo.templates``)."""
