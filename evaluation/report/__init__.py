"""The evaluation's report: the paper's published numbers, our tables and statistics beside them, the
claims and targets judged, the figures."""
