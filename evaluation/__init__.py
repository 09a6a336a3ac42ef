"""The paper's evaluation: every method on the nine configurations, its tables, statistics, figures, report.

It runs the shipped controller on the simulated plant through the bench (:mod:`hil.lockstep`), so it sits one
layer above :mod:`hil`. ``python -m evaluation`` is :mod:`evaluation.cli`.
"""
