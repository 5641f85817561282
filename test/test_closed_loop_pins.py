"""
Short seeded closed-loop runs end where they ended before the speed work (issue 12 item 1).

The values were computed once on main (7415ec5) before the core was made faster; every
optimisation must leave them in place.  On this machine the EKF's and the particle
filter's are reproduced bit for bit (the filter's work buffers take the cloud's memory
order, so BLAS sums its products as before); 1e-9 relative leaves room for another BLAS
build and would still catch any change of the algorithm or of the random draws (other
draws give another run: its figures differ in the first digits, not the ninth).
"""

import math

import pytest

from srcseek_ros.core import closed_loop, params as core_params
from srcseek_ros.core.scenario import scenario_from

REL = 1e-9

# name: (source motion, parameter overrides, seed, duration s)
CASES = {
    'ekf_circular': ('circular', {}, 3, 120.0),
    # the constant-velocity model estimates its motion: the file's known drift is off
    'ekf_straight_cv': ('straight', {'estimator.model': 'constant_velocity',
                                     'estimator.known_velocity': [0.0, 0.0]}, 1, 120.0),
    'ekf_stationary_fields': ('stationary', {'estimator.amplitude.mode': 'estimated',
                                             'estimator.background.mode': 'estimated'}, 2,
                              120.0),
    # the particle filter as before: estimator.pf_kernel reference, noise every predict,
    # numpy's ziggurat normals
    'pf_circular': ('circular', {'estimator.filter': 'particle',
                                 'estimator.pf_kernel': 'reference',
                                 'estimator.pf_normals': 'ziggurat'}, 3, 60.0),
    'pf_straight_cv_clip': ('straight', {'estimator.filter': 'particle',
                                         'estimator.pf_kernel': 'reference',
                                         'estimator.pf_normals': 'ziggurat',
                                         'estimator.model': 'constant_velocity',
                                         'estimator.known_velocity': [0.0, 0.0],
                                         'estimator.max_step_m': 0.2}, 1, 40.0),
    # session 9: the fused kernel (the default), and with the noise every 10 predicts
    'pf_circular_fused': ('circular', {'estimator.filter': 'particle',
                                       'estimator.pf_kernel': 'fused',
                                       'estimator.pf_normals': 'ziggurat'}, 3, 60.0),
    'pf_circular_every_10': ('circular', {'estimator.filter': 'particle',
                                          'estimator.pf_kernel': 'fused',
                                          'estimator.pf_noise_every': 10,
                                          'estimator.pf_normals': 'ziggurat'}, 3, 60.0),
    # session 22: the files' step, fused with Box-Muller normals (estimator.pf_normals)
    'pf_circular_box_muller': ('circular', {'estimator.filter': 'particle',
                                            'estimator.pf_kernel': 'fused',
                                            'estimator.pf_normals': 'box_muller'}, 3, 60.0),
}

# Computed on main before the change (/tmp script: the same runs, keep_trace=True; trace_sum
# is the sum of columns 1-11 of every trace row).
PINNED = {
    'ekf_circular': {
        'terminal_error_m': 0.5609656982575923, 'final_distance_m': 1.3375071077688239,
        'final_trace_p': 0.1559944462007516, 'path_length_m': 71.98936205481675,
        'loops': 32, 'min_distance_m': 0.23728768057682184,
        'final_estimate': [32.04440573039766, 28.88804276376267],
        'final_agent': [32.79545208905085, 28.12612565380033],
        'trace_sum': 170028.01953893455},
    'ekf_straight_cv': {
        'terminal_error_m': 0.9734790199959521, 'final_distance_m': 12.882563165685193,
        'final_trace_p': 2.266290198541791, 'path_length_m': 71.98929720104208,
        'loops': 27, 'min_distance_m': 12.557673457875374,
        'final_estimate': [35.149758855802375, 22.03810931625208],
        'final_agent': [22.319362347671365, 20.72802675011033],
        'trace_sum': 164443.68430148755},
    'ekf_stationary_fields': {
        'terminal_error_m': 0.5630431196359503, 'final_distance_m': 0.5633101187516188,
        'final_trace_p': 0.5700828001543367, 'path_length_m': 71.98932454739908,
        'loops': 27, 'min_distance_m': 0.24035478863211943,
        'final_estimate': [22.436971115315483, 22.995996304170877],
        'final_agent': [22.69202285533722, 23.471665525826644],
        'trace_sum': 132380.04278445974},
    'pf_circular': {
        'terminal_error_m': 0.37707106266959445, 'final_distance_m': 14.053205905417313,
        'final_trace_p': 5.075387359525285, 'path_length_m': 35.99467712480412,
        'loops': 15, 'min_distance_m': 13.900121923778872,
        'final_estimate': [28.287549602175865, 24.630923385571364],
        'final_agent': [19.68534398780817, 13.921135637374583],
        'trace_sum': 87740.43206775773},
    'pf_straight_cv_clip': {
        'terminal_error_m': 11.777792607138101, 'final_distance_m': 21.170404620649037,
        'final_trace_p': 0.0010077462884461618, 'path_length_m': 23.996442223765644,
        'loops': 8, 'min_distance_m': 21.170404620649037,
        'final_estimate': [22.341645988203492, 33.81739971515966],
        'final_agent': [9.326452461863134, 11.345312135487518],
        'trace_sum': 43333.98555427155},
    # Computed on branch pf (session 9) by the same runs.  The fused kernel ends where the
    # reference did (pf_circular) to 1e-13: the same filter in other arithmetic.
    'pf_circular_fused': {
        'terminal_error_m': 0.37707106266955853, 'final_distance_m': 14.053205905417288,
        'final_trace_p': 5.075387359525341, 'path_length_m': 35.99467712480412,
        'loops': 15, 'min_distance_m': 13.900121923778856,
        'final_estimate': [28.287549602175897, 24.630923385571382],
        'final_agent': [19.68534398780817, 13.921135637374615],
        'trace_sum': 87740.43206775775},
    'pf_circular_every_10': {
        'terminal_error_m': 0.6420013247962113, 'final_distance_m': 14.101385450152769,
        'final_trace_p': 3.6983791670103012, 'path_length_m': 35.99467167543293,
        'loops': 15, 'min_distance_m': 13.875955854672425,
        'final_estimate': [28.039186669690345, 24.95503683148041],
        'final_agent': [19.40167939821337, 14.098463006686233],
        'trace_sum': 85373.41531459402},
    # Computed at session 22's change (estimator.pf_normals: box_muller, the new default) by
    # the same runs: other draws, so another run (its figures differ from the ziggurat's in
    # the first digits), which must now stay where it is.
    'pf_circular_box_muller': {
        'terminal_error_m': 0.45877453660800305, 'final_distance_m': 14.104770077111784,
        'final_trace_p': 5.873963713675906, 'path_length_m': 35.994689676481556,
        'loops': 15, 'min_distance_m': 13.888239902544276,
        'final_estimate': [28.652863801290355, 24.287914503845847],
        'final_agent': [19.581650601969418, 13.940423009908098],
        'trace_sum': 81950.87858851334},
}


def _run(name: str, keep_trace: bool) -> dict:
    motion, overrides, seed, duration = CASES[name]
    values = core_params.read_params_file(f'config/paper_{motion}.yaml')
    values.update(overrides)
    sc = scenario_from(core_params.resolve(values, strict=False))
    return closed_loop.run(sc, seed=seed, duration=duration, keep_trace=keep_trace)


def _flat(result: dict, trace: bool) -> dict:
    out = {k: result[k] for k in ('terminal_error_m', 'final_distance_m', 'final_trace_p',
                                  'path_length_m', 'loops', 'min_distance_m')}
    out['final_estimate'] = list(result['final_estimate'])
    out['final_agent'] = list(result['final_agent'])
    if trace:
        out['trace_sum'] = float(sum(sum(row[1:12]) for row in result['trace']))
    return out


@pytest.mark.parametrize('name', sorted(CASES))
def test_seeded_run_ends_where_main_ended(name):
    got = _flat(_run(name, keep_trace=True), trace=True)
    want = PINNED[name]
    assert got['loops'] == want['loops']
    for key, value in want.items():
        for g, w in zip(*(v if isinstance(v, list) else [v] for v in (got[key], value))):
            assert math.isclose(g, w, rel_tol=REL, abs_tol=0.0), f'{name} {key}: {g!r} != {w!r}'


@pytest.mark.parametrize('name', ['ekf_circular', 'pf_circular'])
def test_the_trace_does_not_change_the_run(name):
    """Keeping the trace only records: the run without it ends at the same figures."""
    with_trace = _flat(_run(name, keep_trace=True), trace=False)
    assert _flat(_run(name, keep_trace=False), trace=False) == with_trace
