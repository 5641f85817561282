"""
The motion bank the traced runs of Sessions 5-18 were traced with.

Several tests follow one seeded run of ``config/unknown_field.yaml`` to show what a feature
changed there: a run that failed without the feature and succeeds with it.  Session 19 gave
the file's bank members that turn (``estimator.bank_turn_rate: 0.01``) and a slower switch
rate (``estimator.bank_switch_rate: 0.003``), which changes those runs, and most of the
failures they trace no longer happen.  Those tests keep the three-member bank the runs were
traced with (:data:`BANK_BEFORE_S19`), so each still shows what its feature does.
"""

from srcseek_ros.bench import mismatch

BANK_BEFORE_S19 = {'estimator.bank_turn_rate': 0.0, 'estimator.bank_switch_rate': 0.01}


def cell_params(*args, **kwargs) -> dict:
    """Return :func:`mismatch.cell_params` with the bank the runs were traced with."""
    p = mismatch.cell_params(*args, **kwargs)
    p.update(BANK_BEFORE_S19)
    return p
