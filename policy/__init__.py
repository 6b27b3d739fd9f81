"""Policies: spec, networks, weights, checkpoints, export, and the evaluation controller (``load_controller``)."""


def load_controller(path, view=None):
    """See ``policy.eval_controller.load_controller`` (imported lazily: torch stays out of ``import policy``)."""
    from policy.eval_controller import load_controller as load

    return load(path, view)
