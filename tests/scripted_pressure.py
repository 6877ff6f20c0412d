"""Pressure samples from a script, for calibration without real load or real waiting."""

from rams_daemon.pressure import PressureSample


def scripted(values):
    """A sampler that returns a sample of each R in ``values`` in turn."""
    it = iter(values)
    seq = [0]

    def sample():
        seq[0] += 1
        return PressureSample(seq[0], float(seq[0]), next(it), 0.0, 0.0, None, None, ("cpu", "mem"), "system")

    return sample


def no_sleep(_s):
    pass
