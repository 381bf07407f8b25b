"""Dispersion campaigns (``tvc campaign``): the controllers of tvc_core against many plants."""
