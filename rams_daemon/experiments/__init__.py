"""The paper's experiments on this hardware (``rams-experiments``)."""
