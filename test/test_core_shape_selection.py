"""
``estimator.anisotropy.mode: selected``: the shape chosen by the readings (core).

The ratio's arithmetic on stub filters (sum, forgetting, hysteresis, what is read), the
bank's mixture density against its closed form, the configuration, and seeded closed
loops: on the elongated field the shaped filter is chosen and the source is found where
the isotropic filter alone trails it; on the paper's field the source is found either way.
"""

import math
from pathlib import Path

import pytest

from srcseek_ros.bench import mismatch
from srcseek_ros.core import closed_loop
from srcseek_ros.core.bank import MotionModelBank
from srcseek_ros.core.ekf import EstimatorConfig, UpdateResult
from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.field import GaussianField
from srcseek_ros.core.field_model import AnisotropyPrior, FieldModelConfig, ParameterPrior
from srcseek_ros.core.guidance import estimator_reader
from srcseek_ros.core.params import load
from srcseek_ros.core.scenario import scenario_from
from srcseek_ros.core.shape_selection import (log_predictive_density, ShapeSelection,
                                              with_shape_mode)

ROOT = Path(__file__).resolve().parents[1]


class _Stub:
    """A filter whose reading densities are given: ``log_densities`` in turn."""

    def __init__(self, name, log_densities):
        self.name, self.densities = name, list(log_densities)
        self.predicted, self.updates, self.recentred, self.resets = 0.0, 0, None, 0
        self.rejected = 7 if name == 'iso' else 9
        self.xy = (1.0, 0.0) if name == 'iso' else (2.0, 0.0)

    def predict(self, dt):
        self.predicted += dt

    def update(self, z, agent_xy, variance=None):
        self.updates += 1
        ll = self.densities.pop(0)
        if ll is None:
            return UpdateResult(False, 0.0, 0.0)
        nis = 1.0
        s = math.exp(-2.0 * ll - nis) / (2.0 * math.pi)   # so that the density is ll
        return UpdateResult(True, 0.1, nis, variance=s)

    def reset(self):
        self.resets += 1

    def recentre(self, xy, level=None, floor=None):
        self.recentred = (xy, level, floor)

    def position_xy(self):
        return self.xy

    def trace_position_covariance(self):
        return 1.0 if self.name == 'iso' else 2.0

    position_covariance = property(lambda self: [[1.0, 0.0], [0.0, 1.0]])
    position = property(lambda self: self.position_xy())

    def field_estimate(self):
        return self.name

    def velocity(self):
        return None

    def velocity_covariance(self):
        return None

    def stationary_probability(self):
        return None

    def signal_state(self):
        return 'ok'


def test_the_ratio_sums_forgets_and_changes_filters_past_the_bar():
    """Shaped minus isotropic log densities, times exp(-dt / tau) a predict; hysteresis."""
    iso = _Stub('iso', [0.0, 0.0, 0.0, None, 0.0, 0.0, 0.0])
    shaped = _Stub('shaped', [1.5, 1.6, 0.0, 5.0, -2.0, -3.0, -2.0])
    sel = ShapeSelection(iso, shaped, tau=10.0, nats=3.0)
    read = estimator_reader(sel)           # looked up once, as guidance does
    assert sel.shape_model == 'isotropic' and read()['position'] == (1.0, 0.0)
    sel.update(1.0, (0, 0))
    assert sel.log_likelihood_ratio == pytest.approx(1.5)
    sel.predict(1.0)
    assert sel.log_likelihood_ratio == pytest.approx(1.5 * math.exp(-0.1))
    assert iso.predicted == shaped.predicted == 1.0
    sel.update(1.0, (0, 0))                 # 1.357 + 1.6 = 2.957 < 3
    assert sel.shape_model == 'isotropic'
    r = sel.update(1.0, (0, 0))             # + 0: still below
    assert sel.shape_model == 'isotropic' and r.innovation == 0.1
    sel.update(1.0, (0, 0))                 # one filter did not fuse it: no evidence
    assert sel.log_likelihood_ratio == pytest.approx(1.5 * math.exp(-0.1) + 1.6)
    sel.log_likelihood_ratio = 3.5
    sel.update(1.0, (0, 0))                 # 3.5 - 2 = 1.5: above -3, stays isotropic
    assert sel.shape_model == 'isotropic'
    sel.log_likelihood_ratio = 6.5
    sel.update(1.0, (0, 0))                 # 6.5 - 3 = 3.5 > 3: shaped
    assert sel.shape_model == 'shaped' and sel.selections == 1
    assert read()['position'] == (2.0, 0.0) and read()['field'] == 'shaped'
    assert sel.rejected == 9                # the rest of the API: the chosen filter's
    sel.predict(2.0)
    assert sel.shaped_time_s == 2.0
    sel.update(1.0, (0, 0))                 # 3.5 e^-0.2 - 2 = 0.87: hysteresis keeps shaped
    assert sel.shape_model == 'shaped'
    sel.log_likelihood_ratio = -3.5
    sel._choose()
    assert sel.shape_model == 'isotropic' and sel.selections == 2
    sel.recentre((3.0, 4.0), 1.0, 0.5)
    assert iso.recentred == shaped.recentred == ((3.0, 4.0), 1.0, 0.5)
    sel.reset()
    assert (iso.resets, shaped.resets, sel.selections, sel.log_likelihood_ratio) == (1, 1, 0, 0)
    assert sel.shape_model == 'isotropic' and sel.shaped_time_s == 0.0


def test_past_the_gate_the_chosen_filter_farther_from_the_agent_is_withheld():
    """Farther apart than ``gate_m``: the agent judges; the other published, nothing restarted."""
    iso = _Stub('iso', [0.0] * 7)
    shaped = _Stub('shaped', [4.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    sel = ShapeSelection(iso, shaped, tau=10.0, nats=3.0, gate_m=5.0)
    read = estimator_reader(sel)
    sel.update(1.0, (0, 0))                 # 1 m apart: within the gate; 4 > 3: shaped
    assert sel.shape_model == 'shaped' and not sel.gated and sel.gate_blocks == 0
    shaped.xy = (1.0, 5.0)                  # exactly at the gate: published
    sel.update(1.0, (0, 0))
    assert sel.shape_model == 'shaped' and sel.gate_blocks == 0
    shaped.xy = (1.0, 5.01)                 # past it, and farther from the agent at (0, 0)
    r = sel.update(1.0, (0, 0))
    assert sel.gated and sel.gate_blocks == 1 and sel.shape_model == 'isotropic'
    assert sel.active is shaped and sel.selections == 1          # still the ratio's choice
    assert sel.log_likelihood_ratio == pytest.approx(4.0)        # the ratio goes on
    assert r.accepted and read()['position'] == (1.0, 0.0) and read()['field'] == 'iso'
    assert sel.rejected == 7                # the rest of the API: the published filter's
    sel.predict(1.0)
    assert sel.shaped_time_s == 0.0         # the time the shaped filter was published
    shaped.xy = (1.0, -6.0)
    sel.update(1.0, (1.0, -5.0))            # now the agent is nearer the shaped filter
    assert not sel.gated and sel.gate_blocks == 1 and read()['position'] == (1.0, -6.0)
    iso.xy = (50.0, 0.0)                    # the isotropic one strays; it is not chosen
    sel.update(1.0, (1.0, -5.0))
    assert not sel.gated and sel.shape_model == 'shaped'
    shaped.xy = (math.nan, 0.0)             # a non-finite position has strayed, wherever
    sel.update(1.0, (1.0, -5.0))
    assert sel.gated and sel.gate_blocks == 2 and read()['position'] == (50.0, 0.0)
    sel.reset()
    assert sel.gate_blocks == 0 and not sel.gated
    free = ShapeSelection(_Stub('iso', [4.0]), _Stub('shaped', [8.0]), 10.0, 3.0)
    free.shaped.xy = (1e6, 0.0)             # no gate: the choice is published however far
    free.update(1.0, (0, 0))
    assert free.shape_model == 'shaped' and free.gate_blocks == 0


def test_a_nonsense_memory_or_bar_is_refused():
    """``select_tau`` and ``select_nats`` must be finite and positive; the gate not negative."""
    for kw, name in (({'select_tau': 0.0}, 'select_tau'), ({'select_nats': -1.0}, 'select_nats'),
                     ({'select_tau': math.inf}, 'select_tau'),
                     ({'select_gate_sigmas': -0.5}, 'select_gate_sigmas'),
                     ({'select_gate_sigmas': math.nan}, 'select_gate_sigmas')):
        with pytest.raises(ValueError, match=f'estimator.anisotropy.{name}'):
            AnisotropyPrior('selected', **kw).check()
    AnisotropyPrior('selected', select_gate_sigmas=0.0).check()   # 0: no gate
    with pytest.raises(ValueError, match='gate'):
        ShapeSelection(None, None, 1.0, 1.0, gate_m=-1.0)
    with pytest.raises(ValueError, match='estimator.anisotropy.mode'):
        AnisotropyPrior('both').check()
    with pytest.raises(ValueError, match='estimator.anisotropy.prior_sd'):
        AnisotropyPrior('selected', prior_sd=0.0).check()
    with pytest.raises(ValueError, match='tau'):
        ShapeSelection(None, None, 0.0, 1.0)


def _field_config(shape: AnisotropyPrior, **kw) -> EstimatorConfig:
    return EstimatorConfig(field_model=FieldModelConfig(
        ParameterPrior('estimated', 12.0, 1.0), ParameterPrior('estimated', 14.0, 0.5),
        ParameterPrior('estimated', 0.0, 1.0), shape), **kw)


def test_selected_builds_the_isotropic_and_the_shaped_filter_of_the_same_kind():
    """Mode selected: the same filter twice, the shape known in one and estimated in the other."""
    config = _field_config(AnisotropyPrior('selected', select_tau=60.0, select_nats=2.0),
                           model='bank', bank_mixing='imm')
    sel = make_estimator(GaussianField(), config)
    assert isinstance(sel, ShapeSelection)
    assert isinstance(sel.isotropic, MotionModelBank) and isinstance(sel.shaped, MotionModelBank)
    assert (sel.tau, sel.nats) == (60.0, 2.0)
    assert sel.gate_m == pytest.approx(28.0)    # 2 configured spreads (the prior mean)
    known = EstimatorConfig(field_model=FieldModelConfig(
        anisotropy=AnisotropyPrior('selected', select_gate_sigmas=2.0)))
    assert make_estimator(GaussianField(sigma=9.0), known).gate_m == pytest.approx(18.0)
    assert sel.isotropic.config.field_model.anisotropy.mode == 'known'
    assert sel.shaped.config.field_model.anisotropy.mode == 'estimated'
    assert len(sel.shaped.state_mean()) == len(sel.isotropic.state_mean()) + 2
    assert with_shape_mode(config, 'known').field_model.anisotropy.select_tau == 60.0
    assert sel.field_estimate().anisotropy_sd == (0.0, 0.0)   # the isotropic one, at first


@pytest.mark.parametrize('backend', ['fast', 'filterpy'])
def test_the_bank_density_of_a_reading_all_members_predict_alike(backend):
    """Before any predict every member predicts the reading alike: the mixture is N(z; ., S)."""
    config = _field_config(AnisotropyPrior(), model='bank', bank_mixing='imm', backend=backend)
    bank = make_estimator(GaussianField(), config)
    assert bank.last_log_likelihood is None
    r = bank.update(3.0, (5.0, 4.0))
    assert r.accepted
    want = -0.5 * (r.nis + math.log(2.0 * math.pi * r.variance))
    assert bank.last_log_likelihood == pytest.approx(want, abs=1e-9)
    assert log_predictive_density(bank, r) == bank.last_log_likelihood
    bank.reset()
    assert bank.last_log_likelihood is None


def test_one_filters_density_is_its_gaussian_and_none_when_not_fused():
    """A single filter's density from its update: -(NIS + log 2 pi S) / 2, NIS capped at 25."""
    ekf = make_estimator(GaussianField(), _field_config(AnisotropyPrior()))
    r = ekf.update(3.0, (5.0, 4.0))
    assert log_predictive_density(ekf, r) == pytest.approx(
        -0.5 * (r.nis + math.log(2.0 * math.pi * r.variance)))
    assert log_predictive_density(ekf, UpdateResult(False, 0.0, 0.0)) is None
    capped = UpdateResult(True, 10.0, 100.0, variance=1.0)
    assert log_predictive_density(ekf, capped) == pytest.approx(
        -0.5 * (25.0 + math.log(2.0 * math.pi)))


def _cell_run(motion: str, cell: str, mode: str, seed: int, duration: float) -> tuple:
    p = mismatch.cell_params(ROOT / 'config', str(ROOT / 'config' / 'unknown_field.yaml'),
                             motion, mismatch.select_cells([cell])[0], 'extended')
    p['estimator.anisotropy.mode'] = mode
    p['sim.duration'] = duration
    sc = scenario_from(p)
    made = []

    def make(field, config, s=None):
        made.append(make_estimator(field, config, s))
        return made[-1]

    original = closed_loop.make_estimator
    closed_loop.make_estimator = make
    try:
        r = closed_loop.run(sc, seed=seed)
    finally:
        closed_loop.make_estimator = original
    return r, made[0]


def test_the_elongated_field_selects_the_shape_and_finds_the_moving_source():
    """Straight source, sigma_x = 2 sigma_y: the isotropic file trails it; selected does not."""
    known, _ = _cell_run('straight', 'anisotropic', 'known', 12, 600.0)
    sel_run, sel = _cell_run('straight', 'anisotropic', 'selected', 12, 600.0)
    assert known['final_distance_m'] > 3.0             # the file's loss (Session 19's runs)
    assert sel_run['final_distance_m'] < 3.0
    assert sel_run['terminal_error_m'] < known['terminal_error_m']
    assert sel.shape_model == 'shaped' and sel.shaped_time_s > 300.0


def test_the_paper_field_is_found_with_either_filter_chosen():
    """
    The truth is the model: the source is found as with the shape known.

    The shaped filter, one shape of which is the isotropic, may predict the readings as
    well or better here and be chosen (in this seed from about 57 s on): what matters is
    that its estimate stays on the source.
    """
    known, _ = _cell_run('stationary', 'amplitude_x1', 'known', 0, 300.0)
    run, sel = _cell_run('stationary', 'amplitude_x1', 'selected', 0, 300.0)
    assert run['final_distance_m'] < 3.0
    assert run['terminal_error_m'] < max(0.5, 1.5 * known['terminal_error_m'])
    assert sel.selections >= 1 and math.isfinite(sel.log_likelihood_ratio)


def test_the_files_leave_the_shape_known():
    """Every shipped file keeps ``estimator.anisotropy.mode: known`` (selected is opt-in)."""
    for name in ('paper_stationary', 'paper_straight', 'paper_circular', 'unknown_field',
                 'robot_example'):
        path = ROOT / 'config' / f'{name}.yaml'
        p = load(str(path))
        assert p['estimator.anisotropy.mode'] == 'known', path.name
