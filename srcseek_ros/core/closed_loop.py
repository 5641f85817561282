"""
The closed loop in process: plant, world, estimator and guidance, seeded and deterministic.

This is the batch simulator's engine; the ROS graph runs the same core objects, one per
node, with DDS between them.
"""

from dataclasses import replace
import math
import time
from typing import Optional

from srcseek_ros.core.estimators import make_estimator
from srcseek_ros.core.guidance import estimator_reader
from srcseek_ros.core.methods import make_method, uses_estimate
from srcseek_ros.core.metrics import final_metrics, RunRecorder
from srcseek_ros.core.scenario import Scenario
from srcseek_ros.core.unicycle import propagate

# Bumped whenever the figures of a run change for the same parameters, so that a log of
# runs kept by their parameters (bench part 7's runs log) is not reused across the change.
# 2: a run that stops holds still to the end of its duration, its final figures taken there.
FIGURES_VERSION = 2


def run(scenario: Scenario, seed: Optional[int] = None, strategy: Optional[str] = None,
        duration: Optional[float] = None, keep_trace: bool = False,
        method: Optional[str] = None) -> dict:
    """
    Run the closed loop once; return its metrics (and, if asked, its trajectory).

    ``method`` overrides ``scenario.method`` (``guidance.method``).  The estimator runs only
    for methods that steer by it (``switched_turn``, ``fim_gradient``); for the others the
    estimate fields are ``None`` (NaN in the trace).

    A run whose guidance stops (``converged``) ends its loop there (``sim_time_s``) and the
    agent holds still for the rest of ``duration`` (``held_s``), the source moving on: the
    final figures (``final_distance_m``, ``terminal_error_m`` with the estimate of the
    stop, ``final_truth``) are at the end of ``duration`` whether or not the run stopped.
    With ``guidance.resume_sigma`` > 0 a stop is watched: the loop runs on to the end,
    the agent held still, the estimator and guidance taking the readings, and guidance
    seeks again where they fall (``resumes``); ``stopped_early`` is then whether it holds
    at the end, ``held_s`` for how long.

    ``keep_trace`` adds ``trace``: one row per control step, ``(t, x, y, yaw, truth_x,
    truth_y, est_x, est_y, tr_p, p_xx, p_xy, p_yy, measured)`` - the estimate and its
    covariance after that step's measurement, if ``measured``.
    """
    sc = scenario
    seed = sc.seed if seed is None else seed
    gcfg = sc.guidance if strategy is None else replace(sc.guidance, strategy=strategy)
    duration = sc.duration if duration is None else duration
    # The sensor measures the world (truth.*); the estimator and guidance know only the
    # model (field.*).
    sensor = sc.truth.sensor(seed)
    field = sc.field
    method = sc.method if method is None else method
    ekf = make_estimator(field, sc.estimator, seed) if uses_estimate(method) else None
    guidance = make_method(method, field, gcfg, sc.peers)
    rec = RunRecorder()
    pose = sc.start
    dt = sc.control_period
    meas_dt = sc.measurement_period
    steps = int(round(duration / dt))
    next_meas = 0.0
    last_meas_t = None
    trace = [] if keep_trace else None
    # Bound once: the loop below runs every control tick (plain-float source positions).
    source_xy = sc.source.position_xy
    on_pose = rec.on_pose
    on_command = rec.on_command
    estimating = ekf is not None
    # guidance.resume_sigma: a stop is watched, so the run goes on (held still) after it
    watching = getattr(guidance, 'watches_hold', False)
    read_estimate = estimator_reader(ekf) if estimating else None
    predict = ekf.predict if estimating else None
    update = ekf.update if estimating else None
    measure = sensor.measure
    step = guidance.step
    observe = guidance.observe
    set_estimate = guidance.set_estimate
    truth = source_xy(0.0)
    t = 0.0
    wall0 = time.perf_counter()
    for k in range(steps):
        t = k * dt
        truth = source_xy(t)
        xy = pose.xy
        on_pose(t, xy, truth)
        command = step(t, pose, dt)
        on_command(command.v, command.omega)
        for ev in command.events:
            rec.on_switch(ev.time, ev.loop, ev.position, ev.estimate,
                          source_xy(ev.time), ev.trace_p, ev.lam)
        if guidance.converged and not watching:
            break
        measured = t + 1e-9 >= next_meas
        if measured:
            z = measure(xy, truth, t)
            if estimating:
                if last_meas_t is not None:
                    predict(t - last_meas_t)
                update(z, xy)
            last_meas_t = t
            next_meas += meas_dt
            observe(z, t)
            if estimating:
                set_estimate(**read_estimate())
        if keep_trace:
            if ekf is not None:
                p = ekf.position_covariance
                est = (*ekf.position, ekf.trace_position_covariance(), p[0, 0], p[0, 1],
                       p[1, 1])
            else:
                est = (math.nan,) * 6
            trace.append((t, pose.x, pose.y, pose.yaw, truth[0], truth[1], *est, measured))
        pose = propagate(pose, command.v, command.omega, dt)
        t = (k + 1) * dt
    else:
        truth = source_xy(t)
        on_pose(t, pose.xy, truth)
    held = 0.0
    if guidance.converged:   # held since the stop (the switching point that closed it)
        stop_t = getattr(guidance, 'converged_time', None)
        held = max(steps * dt - (t if stop_t is None else stop_t), 0.0)
    if guidance.converged and not watching:
        # Held still to the end of the run, as the guidance node holds on a stop
        # (guidance.stop_on_converged): the final figures are at the run's end, so a stop
        # on a source that moves counts as the loss it is, not as where the source was then.
        xy = pose.xy
        for j in range(k + 1, steps + 1):
            truth = source_xy(j * dt)
            on_pose(j * dt, xy, truth)
    wall = time.perf_counter() - wall0
    out = {
        'seed': seed,
        'strategy': gcfg.strategy,
        **final_metrics(rec, pose.xy, None if ekf is None else ekf.position, truth),
        'stopped_early': guidance.converged,
        'stop_reason': guidance.stop_reason,
        'sim_time_s': t,
        'held_s': held,
        'resumes': getattr(guidance, 'resumes', 0),
        'found_refusals': getattr(guidance, 'found_refusals', 0),
        'level_refusals': getattr(guidance, 'level_refusals', 0),
        'wall_time_s': wall,
        'final_agent': [pose.x, pose.y],
        'final_estimate': None if ekf is None else [float(v) for v in ekf.position],
        'final_truth': [float(truth[0]), float(truth[1])],
        'final_trace_p': None if ekf is None else ekf.trace_position_covariance(),
        'ekf_rejected': 0 if ekf is None else ekf.rejected,
        'position_resets': 0 if ekf is None else ekf.position_resets,
        'method': method,
    }
    out['realtime_factor'] = t / wall if wall > 0 else math.inf
    out['switches'] = rec.series()
    if keep_trace:
        out['trace'] = trace
    return out
