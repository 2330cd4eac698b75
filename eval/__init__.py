"""Evaluation (DESIGN.md): homography similarity, closed-loop policy evaluation, tactical and coverage
metrics, plots and HTML reports."""
