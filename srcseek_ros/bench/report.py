"""The Markdown report of a benchmark run; every number is read from the results dict."""

import os
from pathlib import Path
from typing import Dict, List, Optional, Set, Tuple

from srcseek_ros.bench.common import MOTIONS, STRATEGIES
from srcseek_ros.bench.sensitivity import SWEEP_MOTIONS
from srcseek_ros.bench.table import cell_key, CELLS

PRESET_TEXT = {
    'paper': 'paper read literally (literal switching, printed lambda, c = 1; stop rule '
             '"paper" for the stationary source, "never" for the moving ones)',
    'paper_nostop': 'paper read literally, never stopping',
    'recommended': 'recommended preset (config/ as it stands)',
}


def f(v, digits: int = 2, pct: bool = False) -> str:
    """Format a number for a table cell; ``-`` for missing."""
    if v is None:
        return '-'
    if isinstance(v, bool):
        return 'yes' if v else 'no'
    if pct:
        return f'{100.0 * v:.0f}%'
    if isinstance(v, int):
        return str(v)
    if abs(v) >= 1000:
        return f'{v:.0f}'
    return f'{v:.{digits}f}'


def _q(stats: dict, digits: int = 2) -> str:
    return f'{f(stats["median"], digits)} / {f(stats["mean"], digits)} / {f(stats["p90"], digits)}'


def _rel(path: Path, report: Path) -> str:
    return os.path.relpath(path, report.parent).replace(os.sep, '/')


def _header(res: dict) -> List[str]:
    m = res['machine']
    return [
        '# Benchmarks', '',
        f'Produced by `{res["command"]}` (srcseek_ros bench) on {res["started"]}; wall time '
        f'{res["wall_time_s"]:.0f} s.', '',
        f'Machine: {m["cpu"]}, {m["cores"]} cores (shared with other jobs; load average '
        f'{m["loadavg_start"]} at the start), {m["platform"]}, Python {m["python"]}, '
        f'numpy {m["numpy"]}, filterpy {m["filterpy"]}. Runs of parts 1, 2, 4 and 5 on '
        f'{res.get("engine") or "a pool of at most " + str(res["workers"]) + " processes"}.',
        '',
        'Every number below is in `' + res['json_name'] + '` and was measured by the command. '
        'Success = final distance agent-source <= 3 m. Time to 2 m is relative to the '
        'straight-line time |x0 - s0| / u; a run that never came within 2 m counts as '
        'infinitely slow (so a median can be "-").', ''] + [
        f'Part(s) {", ".join(str(p) for p in u["parts"])} rerun and merged by '
        f'`{u["command"]}` on {u["started"]} (load average {u["machine"]["loadavg_start"]} '
        f'at its start); the numbers of those parts are from that run.'
        for u in res.get('updates', [])] + ([''] if res.get('updates') else [])


def _part1(res: dict, report: Path) -> List[str]:
    p1 = res['part1']
    out = ["## 1. The paper's table, statistically", '',
           f'{len(p1["seeds"])} seeds per cell (seeds {p1["seeds"][0]}-{p1["seeds"][-1]}); '
           f'settings of each preset:', '']
    for key, cell in p1['cells'].items():
        s = cell['parameters']
        out.append(f'- `{key}`: {PRESET_TEXT[cell["preset"]]}: ' + ', '.join(
            f'{k}={v}' for k, v in s.items()))
    out.append('')
    out.append('Columns: terminal estimation error and final distance as median / mean / '
               "p90 (m); the paper's Table I is a single run with unstated settings.")
    out.append('')
    for motion in MOTIONS:
        out += [f'### {motion}', '',
                '| preset | strategy | success | est. error (m) | final distance (m) | '
                't(2 m) / t_line median / p90 | reached 2 m | stopped early | loops (median) '
                '| paper Table I error |',
                '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
        for m2, preset in CELLS:
            if m2 != motion:
                continue
            cell = p1['cells'][cell_key(motion, preset)]
            for strategy in STRATEGIES:
                s = cell['strategies'][strategy]
                t2 = s['time_to_2m_ratio']
                out.append(
                    f'| {preset} | {strategy} | {f(s["success_rate"], pct=True)} | '
                    f'{_q(s["terminal_error_m"], 3)} | {_q(s["final_distance_m"])} | '
                    f'{f(t2["median"])} / {f(t2["p90"])} | {f(s["reached_2m_rate"], pct=True)}'
                    f' | {f(s["stopped_early_rate"], pct=True)} | {f(s["loops"]["median"], 0)}'
                    f' | {f(s["paper_table_i_error_m"], 3)} |')
        out.append('')
        for m2, preset in CELLS:
            if m2 == motion and cell_key(motion, preset) in res.get('figures', {}).get(
                    'loops', {}):
                path = Path(res['figures']['loops'][cell_key(motion, preset)])
                out.append(f'![{motion} {preset}]({_rel(path, report)})')
        out.append('')
    same = res.get('joint_equals_est')
    if same:
        out += ['Joint vs est, run by run (same seed): fraction of seeds whose terminal '
                'error and final distance agree to 1e-6 m:', '']
        out += [f'- `{k}`: {f(v, pct=True)}' for k, v in same.items()]
        out.append('')
    return out


def _part2(res: dict, report: Path) -> List[str]:
    p1 = res['part1']
    out = ['## 2. Against the limit', '',
           'Bound of the measurements each run actually took: Fisher information '
           '`GaussianField.fisher(x_k, s_k)` at the agent position and the true source of '
           'every measurement, on top of the prior P0^-1. "static" = (P0^-1 + sum J_k)^-1, '
           'no process noise: the bound for the stationary source. "rw" = the posterior CRB '
           'of the filter own random-walk model, I_k = (I_{k-1}^-1 + Q)^-1 + J_k with '
           'Q = q dt I: for the moving sources (deterministic in truth) this is the bound of '
           'an estimator that believes the source random-walks with that Q, a reference '
           'rather than a strict bound. Values are at the end of the run (at the stop for '
           'runs that stopped). NEES = e^T P^-1 e (2 dof) with the EKF covariance P; a '
           'consistent filter has 95% of steps in [' + f'{res["nees_band_2dof"][0]:.3f}, '
           f'{res["nees_band_2dof"][1]:.2f}' + '] and a mean of 2; the ensemble mean over N '
           'seeds at the end should fall in the chi-square(2N)/N 95% band. NEES and in-band '
           'columns are medians over runs of per-run figures.', '',
           '| cell | strategy | RMSE (m) | sqrt CRB static (m) | sqrt CRB rw (m) | '
           'RMSE / CRB static | RMSE / CRB rw | per-run err/CRB rw median | NEES: median over '
           'steps / mean over steps | steps in 95% band | final ensemble NEES [band] |',
           '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for key, cell in p1['cells'].items():
        for strategy in STRATEGIES:
            lim = cell['strategies'][strategy].get('limits')
            if not lim:
                continue
            b = lim['final_nees_band_95']
            out.append(
                f'| {key} | {strategy} | {f(lim["rmse_final_error_m"], 3)} | '
                f'{f(lim["crb_static_rmse_m"], 3)} | {f(lim["crb_rw_rmse_m"], 3)} | '
                f'{f(lim["rmse_over_crb_static"], 1)} | {f(lim["rmse_over_crb_rw"], 1)} | '
                f'{f(lim["per_run_error_over_crb_rw"]["median"], 1)} | '
                f'{f(lim["nees_step_median"]["median"], 1)} / '
                f'{f(lim["nees_time_mean"]["median"], 0)} | '
                f'{f(lim["nees_in_95_band_frac"]["median"], pct=True)} | '
                f'{f(lim["final_nees_ensemble_mean"], 1)} [{f(b[0])}, {f(b[1])}] |')
    out.append('')
    for key, path in res.get('figures', {}).get('limits', {}).items():
        out.append(f'![limits {key}]({_rel(Path(path), report)})')
    out.append('')
    return out


ESTIMATOR_NAMES = {'ekf_fast': 'EKF, backend fast (default)',
                   'ekf_filterpy': 'EKF, backend filterpy',
                   'pf': "particle filter (the config's step)",
                   'pf_fused': 'particle filter, kernel fused, ziggurat normals (the step '
                               'before session 22)',
                   'pf_reference': 'particle filter, kernel reference, ziggurat normals, '
                                   'noise every predict',
                   'pf_fast': 'particle filter, kernel fused, noise every 10 predicts'}


def _speed_cell(b: dict) -> str:
    """Format a closed-loop speed: the median, and its repeats' range if there are several."""
    cell = f(b.get('sim_s_per_wall_s'), 0)
    low, high = b.get('sim_s_per_wall_s_range', (None, None))
    if b.get('repeats', 1) > 1 and low is not None:
        cell += f' ({f(low, 0)}-{f(high, 0)})'
    return cell


def _part3(res: dict) -> List[str]:
    c = res['part3']
    out = ['## 3. Compute cost', '', '### 3a. Core (one process, one core)', '',
           f'- EKF predict + update per measurement: {f(c["ekf_update"]["median_us"], 1)} us '
           f'(median of {c["ekf_update"]["repeats"]} x {c["ekf_update"]["measurements"]}).',
           f'- Guidance tick (step + observe + set_estimate): '
           f'{f(c["guidance_step"]["median_us"], 1)} us.',
           f'- Plant + sensor alone per 0.1 s step: {f(c["plant_sensor_us_per_step"], 1)} us.']
    bank = c.get('bank_step')
    if bank:
        members = f'{bank["members"]} members' if 'members' in bank else 'its members'
        out.append(f'- Motion bank (`config/unknown_field.yaml`: {members}, IMM, A, '
                   f'sigma and b estimated) predict + update + the estimate guidance reads, '
                   f'per 0.1 s step: {f(bank["wall_us"], 1)} us wall, {f(bank["cpu_us"], 1)} us '
                   f'CPU (mean of {bank["steps"]}).')
    out.append('')
    updates = c.get('update_by_estimator')
    speeds = c.get('batch_by_estimator')
    if updates and speeds:
        n_pf = c.get('pf_particles')
        repeats = max((b.get('repeats', 1) for by in speeds.values() for b in by.values()),
                      default=1)
        alternated = (f', the median of {repeats} repeats with the estimators alternated '
                      '(slowest-fastest)' if repeats > 1 else '')
        out += ['Estimators side by side, measured in the same run (predict + update: median '
                'of 5 repeats; closed loop: recommended preset, joint, stop rule never, '
                f'sim s per wall s per source{alternated}):', '',
                '| estimator | predict + update (us) | stationary | straight | circular | '
                'us per 0.1 s step (circular) |', '| --- | --- | --- | --- | --- | --- |']
        for kind, u in updates.items():
            b = speeds.get(kind, {})
            name = ESTIMATOR_NAMES.get(kind, kind)
            if kind.startswith('pf') and n_pf:
                name += f' ({n_pf} particles)'
            cells = ' | '.join(_speed_cell(b.get(m, {}))
                               for m in ('stationary', 'straight', 'circular'))
            out.append(f'| {name} | {f(u["median_us"], 1)} | {cells} | '
                       f'{f(b.get("circular", {}).get("us_per_step"), 1)} |')
        fast, slow = updates.get('ekf_fast'), updates.get('ekf_filterpy')
        if fast and slow:
            loop = [speeds['ekf_fast'][m]['sim_s_per_wall_s']
                    / speeds['ekf_filterpy'][m]['sim_s_per_wall_s']
                    for m in speeds['ekf_fast'] if m in speeds.get('ekf_filterpy', {})]
            ratio = slow['median_us'] / fast['median_us']
            out += ['', f'EKF backend fast over filterpy: {ratio:.1f}x faster per measurement, '
                        f'{min(loop):.1f}-{max(loop):.1f}x the closed-loop speed (the fast '
                        "backend equals filterpy's EKF to 1e-9 relative on random inputs, "
                        'test/test_core_fastpath.py).']
        out.append('')
    out += ['Closed loop with the default estimator:', '',
            '| source | runs | sim s | wall s | sim s per wall s | us per 0.1 s step |',
            '| --- | --- | --- | --- | --- | --- |']
    for motion, b in c['batch'].items():
        out.append(f'| {motion} | {b["runs"]} | {f(b["sim_s"], 0)} | {f(b["wall_s"], 2)} | '
                   f'{f(b["sim_s_per_wall_s"], 0)} | {f(b["us_per_step"], 1)} |')
    for key in ('profile', 'profile_pf'):
        prof = c.get(key)
        if not prof:
            continue
        name = ESTIMATOR_NAMES.get(prof.get('estimator', 'ekf_fast'), 'EKF')
        out += ['', f'cProfile of one circular-source run ({name}; recommended preset, joint; '
                    f'{f(prof["total_s"], 2)} s under the profiler), time by module:', '']
        out += [f'- {k}: {v:.1f}%' for k, v in prof['by_module_pct'].items()]
        out += ['', '| function | calls | tottime (s) | % |', '| --- | --- | --- | --- |']
        for r in prof['top']:
            out.append(f'| `{r["function"]}` | {r["calls"]} | {f(r["tottime_s"], 3)} | '
                       f'{f(r["tottime_pct"], 1)} |')
    per_step = c['batch'].get('circular', {}).get('us_per_step')
    if per_step:
        ekf = c['ekf_update']['median_us']
        gd = c['guidance_step']['median_us']
        plant = c['plant_sensor_us_per_step']
        out += ['', f'Where the time goes per 0.1 s step ({f(per_step, 1)} us): EKF '
                    f'{f(ekf, 1)} us ({100 * ekf / per_step:.0f}%), guidance {f(gd, 1)} us '
                    f'({100 * gd / per_step:.0f}%), plant + sensor {f(plant, 1)} us '
                    f'({100 * plant / per_step:.0f}%), the rest (loop, recording, the '
                    f'estimate handed to guidance) {f(per_step - ekf - gd - plant, 1)} us.']
    out.append('')
    return out + _part3b(res) + _part3c(res)


def _part3b(res: dict) -> List[str]:
    """Part 3b: the graph over DDS, each real-time factor with both bring-ups."""
    ros = res.get('part3b')
    out = ['### 3b. ROS graph (`sim` bring-up over DDS)', '']
    if not ros or not ros.get('available'):
        return out + [f'Not measured: {ros.get("reason") if ros else "part 3b not run"}.', '']
    out += [f'Source: {ros["params"]}, {ros["duration_s"]} s simulated per run, one run per '
            f'real-time factor; counts from the bag and summary.json. Measurement '
            f'period {ros["measurement_period_s"]} s.', '',
            '| RTF asked | bring-up | ended | sim s | wall s | achieved RTF | measurements '
            'expected / in bag / fused (estimates) | dropped | latency meas -> first cmd_vel '
            'p50 / p99 (wall ms) | CPU % total | CPU % per process |',
            '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in ros['runs']:
        cpu = ', '.join(f'{k} {v:.0f}' for k, v in sorted(r.get('cpu_pct', {}).items()))
        lat = r.get('latency_wall_ms') or {}
        out.append(f'| {f(r["rtf"], 1)} | {r.get("bringup", "processes")} | {r.get("ended")} | '
                   f'{f(r.get("sim_time_s"), 1)} | {f(r.get("wall_time_s"), 1)} | '
                   f'{f(r.get("achieved_rtf"), 1)} | {r.get("expected_measurements")} / '
                   f'{r.get("bag_measurements")} / {r.get("bag_estimates")} | '
                   f'{r.get("dropped")} | {f(lat.get("p50"), 0)} / {f(lat.get("p99"), 0)} | '
                   f'{f(r.get("cpu_total_pct"), 0)} | {cpu} |')
    by = ros.get('max_rtf_no_drops_by_bringup') or {'processes': ros.get('max_rtf_no_drops')}
    best = ', '.join(f'{k} **{f(v, 1)}**' for k, v in by.items())
    out += ['', f'Highest real-time factor asked with no dropped measurements: {best} (of '
                f'those tried, one run each, on a host shared with other jobs: drops need '
                f'not grow monotonically with the factor). ' + ros.get('note', '') + ' The '
                'recorder stamps receipt on the simulated clock, which advances in /clock '
                'steps (the plant publishes /clock every guidance control period, 0.1 s sim), '
                'so latencies are resolved to 100 ms / RTF of wall time (0 = within one clock '
                'step). CPU % = CPU seconds of the process (start-up included) over the wall '
                'time of its run; bringup = the sim process (its monitor; composed: the whole '
                'graph).', '',
            'Long runs: `python -m srcseek_ros soak` runs the graph for a simulated hour and '
            'reports memory growth per node, dropped messages and convergence; its measured '
            'results and command are in [SOAK.md](SOAK.md).', '']
    return out


HOPS = (('measurement_to_estimate_ms', 'measurement -> estimate'),
        ('estimate_to_cmd_vel_ms', 'estimate -> first cmd_vel received after it'),
        ('estimate_to_next_tick_cmd_vel_ms', 'estimate -> first cmd_vel of a later tick'),
        ('estimate_to_tick_ms', '  of which: wait for the tick'),
        ('estimate_to_cmd_vel_beyond_tick_ms', '  of which: beyond the tick'))
BASES = (('callback', 'probe callback'), ('dds_receipt', 'DDS reception at the probe'),
         ('publish', "publishers' source stamps"))


def _q3(q: Optional[dict]) -> str:
    if not q or not q.get('n'):
        return '-'
    return f'{f(q["p50"], 2)} / {f(q["p99"], 2)} / {f(q["max"], 2)}'


def _part3c(res: dict) -> List[str]:
    lat = res.get('part3c')
    out = ['### 3c. Latency per hop (probe subscriber, wall clock, microsecond resolution)',
           '']
    if not lat or not lat.get('available'):
        out += [f'Not measured: {lat.get("reason") if lat else "part 3c not run"}.', '']
        return out
    out += [f'Source: {lat["params"]}, {lat["duration_s"]} s simulated per run, guidance '
            f'control period {lat["control_period_s"]} s, measurement period '
            f'{lat["measurement_period_s"]} s. Each cell: p50 / p99 / max in wall ms.', '']
    out += _latency_goal_table(lat)
    repeated = lat.get('repeats', 1) > 1
    for r in lat['runs']:
        pr = r.get('probe') or {}
        bases = [(b, label) for b, label in BASES if b in pr]
        c, b = pr.get('counts') or {}, r.get('bag_counts') or {}
        out.append(f'RTF {f(r["rtf"], 0)} ({r.get("bringup", "processes")}, ticks on '
                   f'{pr.get("tick_source", "timer")}'
                   + (f', repeat {r.get("repeat")}' if repeated else '')
                   + f'): ended {r.get("ended")} (attempt '
                   f'{r.get("attempts", 1)}), sim '
                   f'{f(r.get("sim_time_s"), 1)} s, dropped {r.get("dropped")}; the probe '
                   f'received {c.get("measurement")} measurements, {c.get("estimate")} '
                   f'estimates stamped in (0, {lat["duration_s"]}] s, {c.get("cmd_vel")} '
                   f'cmd_vel, {c.get("odom", 0)} odom, {c.get("clock")} /clock (the bag: '
                   f'{b.get("measurement")} / '
                   f'{b.get("estimate")} / {b.get("cmd_vel")} of the first three, whole run); '
                   f'tick phase {f(pr.get("tick_phase_ms"), 1)} ms (the commands suggest '
                   f'{f(pr.get("tick_phase_seen_ms"), 1)}).'
                   + (f' Error: {r.get("error") or pr.get("error")}.'
                      if r.get('error') or pr.get('error') else ''))
        if not bases or not c.get('estimate'):
            out.append('')
            continue
        out += ['', '| hop | ' + ' | '.join(label for _, label in bases) + ' |',
                '| --- |' + ' --- |' * len(bases)]
        for key, label in HOPS:
            out.append(f'| {label} | ' + ' | '.join(_q3(pr[b].get(key)) for b, _ in bases)
                       + ' |')
        wait = pr['publish' if 'publish' in pr else 'callback']
        w = wait['estimate_to_tick_ms'].get('p50')
        t = wait['estimate_to_next_tick_cmd_vel_ms'].get('p50')
        if w is not None and t:
            out += ['', f'At RTF {f(r["rtf"], 0)} ({r.get("bringup", "processes")}) the wait '
                        f'for the tick is {100 * w / t:.0f}% '
                        f'of the median estimate -> cmd_vel of a later tick ({f(w, 1)} of '
                        f'{f(t, 1)} ms, publish times): what acting on an estimate at once '
                        f'would save.']
        out.append('')
    out += [lat.get('note', ''), '']
    return out


def _latency_goal_table(lat: dict) -> List[str]:
    """Issue 12's latency goals: each repeat's p99 of the two goal hops, and the count met."""
    goals = lat.get('goals')
    if not goals:
        return []
    goal = f(goals[0]['goal_ms'], 0)
    out = [f'Against the goal (p99 <= {goal} ms wall; {goals[0]["base"]} times): the p99 of '
           f'every repeat ({lat.get("repeats", 1)} of each RTF and bring-up, run in turn), '
           f'and how many meet {goal} ms.', '',
           '| RTF | bring-up | runs | dropped | measurement -> estimate p99 (ms) | within '
           f'{goal} ms | beyond the tick p99 (ms) | within {goal} ms |',
           '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for g in goals:
        cells = []
        for hop in ('measurement_to_estimate_ms', 'estimate_to_cmd_vel_beyond_tick_ms'):
            h = g['hops'][hop]
            cells += [', '.join(f(v, 2) for v in h['p99_ms']) or '-',
                      f'{h["within_goal"]} of {h["measured"]}']
        out.append(f'| {f(g["rtf"], 0)} | {g["bringup"]} | {g["runs"]} | {g["dropped"]} | '
                   + ' | '.join(cells) + ' |')
    return out + ['']


def _part4(res: dict, report: Path) -> List[str]:
    p4 = res['part4']
    out = ['## 4. Sensitivity and robustness', '',
           'Base: the recommended preset of the '
           f'{" and ".join(p4.get("motions", SWEEP_MOTIONS))} source(s); one '
           f'parameter changed at a time; {len(p4["seeds"])} seeds per point (start poses: '
           f'{len(p4["pose_seeds"])} per pose); {p4["unique_runs"]} distinct runs. '
           f'"works" = success >= 80%, "breaks" = success < 50%.', '']
    for sweep in p4['sweeps']:
        rows = [r for r in p4['rows'] if r['sweep'] == sweep['name']]
        out += [f'### {sweep["name"]}: {sweep["label"]}', '',
                '| source | strategy | variant | ' + ' | '.join(
                    str(v) for v in sweep['values']) + ' | works at | breaks at |',
                '| --- | --- | --- | ' + ' | '.join('---' for _ in sweep['values'])
                + ' | --- | --- |']
        for j in p4['judgement']:
            if j['sweep'] != sweep['name']:
                continue
            cells = []
            for v in sweep['values']:
                r = next((r for r in rows if r['value'] == v and r['motion'] == j['motion']
                          and r['strategy'] == j['strategy'] and r['variant'] == j['variant']),
                         None)
                cells.append('-' if r is None else
                             f'{f(r["success_rate"], pct=True)} '
                             f'({f(r["terminal_error_m"]["median"])} m)')
            out.append(f'| {j["motion"]} | {j["strategy"]} | {j["variant"] or "-"} | '
                       + ' | '.join(cells) + f' | {j["works_at"] or "none"} | '
                       f'{j["breaks_at"] or "none"} |')
        fig = res.get('figures', {}).get('sweeps', {}).get(sweep['name'])
        out += ['', 'Cells: success (median terminal estimation error).', '']
        if fig:
            out += [f'![{sweep["name"]}]({_rel(Path(fig), report)})', '']
    out += ['### start poses', '',
            'Agent start on the circle of radius |x0 - s0| around the source start, 20 '
            'positions, headings = bearing to the source plus a seeded uniform offset; EKF '
            'prior unchanged.', '',
            '| source/strategy | poses | poses with success >= 80% | mean success | '
            'failing poses (x, y, yaw) |', '| --- | --- | --- | --- | --- |']
    for key, s in p4['start_poses'].items():
        failing = '; '.join(f'({p[0]:.1f}, {p[1]:.1f}, {p[2]:.2f})'
                            for p in s['failing_poses']) or 'none'
        out.append(f'| {key} | {s["poses"]} | {s["poses_success_ge_80pct"]} | '
                   f'{f(s["mean_success_rate"], pct=True)} | {failing} |')
    out.append('')
    return out


def _part5(res: dict) -> List[str]:
    p5 = res['part5']
    band = res['nees_band_2dof']
    out = ['## 5. The estimator: EKF, UKF and particle filter', '',
           f'`estimator.filter: extended` (the EKF of the paper) against `unscented` (the '
           f'UKF of filterpy, scaled sigma points, alpha = 1, beta = 2, kappa = 3 - n) and '
           f'`particle` (a bootstrap particle filter, 2000 particles, systematic resampling '
           f'below half the effective sample size, roughening), on the recommended set-up '
           f'with strategy `{p5["strategy"]}` (= joint here), '
           f'{len(p5["seeds"])} seeds each, the same seeds for every filter. Columns as in '
           f'parts 1 and 2 (NEES band per step [{band[0]:.3f}, {band[1]:.2f}]); "us per step" '
           'is the wall time of one 0.1 s control step of the whole closed loop in the '
           'worker processes of the benchmark.', '',
           '| source | filter | success | terminal error median (p90) (m) | time to 2 m / '
           'straight-line time, median | NEES: median over steps | steps in 95% band | '
           'final ensemble NEES [band] | us per step |',
           '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in p5['rows']:
        lim = r.get('limits') or {}
        b = lim.get('final_nees_band_95') or [None, None]
        out.append(
            f'| {r["motion"]} | {r["filter"]} | {f(r["success_rate"], pct=True)} | '
            f'{f(r["terminal_error_m"]["median"], 3)} ({f(r["terminal_error_m"]["p90"], 3)}) | '
            f'{f(r["time_to_2m_ratio"]["median"])} | '
            f'{f((lim.get("nees_step_median") or {}).get("median"), 1)} | '
            f'{f((lim.get("nees_in_95_band_frac") or {}).get("median"), pct=True)} | '
            f'{f(lim.get("final_nees_ensemble_mean"), 1)} [{f(b[0])}, {f(b[1])}] | '
            f'{f(r["us_per_step"], 0)} |')
    out += ['', 'Seed by seed (each run against the EKF run of the same seed):', '']
    for motion, by_kind in p5['paired'].items():
        for kind, p in by_kind.items():
            out.append(f'- {motion}, {kind}: time to 2 m over the EKF time, median '
                       f'{f(p["time_to_2m_over_ekf"]["median"])} '
                       f'(p90 {f(p["time_to_2m_over_ekf"]["p90"])}); sooner in '
                       f'{f(p["reaches_2m_sooner_rate"], pct=True)} of seeds; terminal error '
                       f'minus the EKF error, median '
                       f'{f(p["terminal_error_minus_ekf_m"]["median"], 3)} m; per-run NEES '
                       f'median over the EKF one, median '
                       f'{f(p["nees_median_over_ekf"]["median"])}.')
    out.append('')
    return out


def _part6(res: dict, report: Path) -> List[str]:
    p6 = res['part6']
    out = ['## 6. The mismatch matrix: truth against model', '',
           'The world (`truth.*`: the field the sensor measures) differs from what the '
           'configuration believes (`field.*`). The truth is the field of the paper scaled by the '
           'cell, the same for every configuration; each configuration keeps its own model '
           'and prior. Anisotropic: sigma_x = 2 sigma_y with the area of the model (sqrt(2) sigma '
           'by sigma / sqrt(2), axes along x and y). Far start: the agent 3 sigma from the '
           'source on the bearing of the paper start, P0 = 400 m^2. '
           f'{p6["seeds"]} seeds per cell for the own filter of the configuration, '
           f'{p6["other_filter_seeds"]} for the others'
           + (f', from seed {p6["seed_start"]}' if p6.get('seed_start') else '')
           + f'; {p6["runs"]} runs. Columns per '
           'filter: success (final distance <= 3 m) / median terminal error (m) / time to '
           '2 m over the straight-line time, median.', '']
    labels = {c['key']: c['label'] for c in p6['cells']}
    for config in p6['configs']:
        out += [f'### {config} (`{p6["config_files"][config]}`, own filter '
                f'`{p6["default_filter"][config]}`)', '']
        filters = p6['filters']
        out += ['| source | truth | ' + ' | '.join(filters) + ' |',
                '| --- | --- | ' + ' | '.join('---' for _ in filters) + ' |']
        for motion in p6['motions']:
            for cell in p6['cells']:
                row = {r['filter']: r for r in p6['rows'] if r['config'] == config
                       and r['motion'] == motion and r['cell'] == cell['key']}
                if not row:
                    continue
                vals = []
                for kind in filters:
                    r = row.get(kind)
                    vals.append('-' if r is None else
                                f'{f(r["success_rate"], pct=True)} / '
                                f'{f(r["terminal_error_m"]["median"])} / '
                                f'{f(r["time_to_2m_ratio"]["median"])}')
                out.append(f'| {motion} | {labels[cell["key"]]} | ' + ' | '.join(vals) + ' |')
        out.append('')
        fig = res.get('figures', {}).get('mismatch', {}).get(config)
        if fig:
            out += [f'![mismatch {config}]({_rel(Path(fig), report)})', '']
    return out


def _part7(res: dict, report: Path) -> List[str]:
    p7 = res['part7']
    out = ["## 7. The paper's method against its peers", '',
           f'Every method on the same cells, {len(p7["seeds"])} seeds each, the same seeds, '
           'unicycle bounds (agent.speed, agent.turn_rate) and sensor; no method sees the '
           "truth. switched_turn = the paper's loops with the config file's settings "
           "(strategy joint); the peers' own parameters were tuned once on the stationary "
           'case (config/peers_tuned.yaml) and frozen; on moving sources every method '
           'tracks (no stop). Success: final distance <= 3 m. "Stays within 3 m": share of '
           'the time after first reaching 2 m spent within 3 m (median). Terminal error only '
           'where the method has an estimate. Largest omega: over all runs; largest change '
           'of omega per tick: median over runs (p90).', '',
           '| cell | method | success | time to 2 m / straight-line, median (p90) | '
           'stays within 3 m | path length median (m) | final distance median (p90) (m) | '
           'terminal error median (m) | largest omega (rad/s) | largest change of omega '
           'per tick (rad/s) |',
           '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for r in p7['rows']:
        err = r['terminal_error_m']
        out.append(
            f'| {r["cell"]} | {r["method"]} | {f(r["success_rate"], pct=True)} | '
            f'{f(r["time_to_2m_ratio"]["median"])} ({f(r["time_to_2m_ratio"]["p90"])}) | '
            f'{f(r["stay_within_3m_share"]["median"], pct=True)} | '
            f'{f(r["path_length_m"]["median"], 0)} | '
            f'{f(r["final_distance_m"]["median"])} ({f(r["final_distance_m"]["p90"])}) | '
            f'{"-" if err is None else f(err["median"])} | '
            f'{f(r["max_abs_omega_rad_s"])} | '
            f'{f(r["max_omega_change_rad_s"]["median"])} '
            f'({f(r["max_omega_change_rad_s"]["p90"])}) |')
    for m in ([p7['matrix']] if p7.get('matrix') else []) + list(p7.get('more_matrices', [])):
        out += _matrix_tables(m, p7['methods'])
    if p7.get('figure'):
        out += ['', f'![one path per method, success against mismatch per method]'
                    f'({_rel(Path(p7["figure"]), report)})']
    out += ['', 'Frozen peer parameters: ' + '; '.join(
        f'{m}: ' + ', '.join(f'{k}={v}' for k, v in params.items())
        for m, params in p7['tuning'].items()) + '.', '']
    return out


def _matrix_tables(m: dict, methods: List[str]) -> List[str]:
    """
    One table per source motion of a part 7 matrix block (its seeds, its cells).

    A method with no row in a cell (not run there, e.g. a row added later over fewer
    cells) shows "-", as does a method the block never ran.
    """
    labels = {c['name']: c.get('label', c['name']) for c in m['cells']}
    rows = {(r['cell'], r['method']): r for r in m['rows']}
    shown = [x for x in methods if any(k[1] == x for k in rows)]
    out: List[str] = []
    for motion in dict.fromkeys(c.get('motion', 'stationary') for c in m['cells']):
        cells = [c for c in m['cells'] if c.get('motion', 'stationary') == motion]
        out += ['', f"The mismatch matrix, {motion} source (part 6's cells, "
                    f'{len(m["seeds"])} seeds a cell, the same frozen parameters): success, '
                    'time to 2 m / straight-line (median), final distance (median, m); '
                    '"-" = not run.', '',
                '| mismatch | ' + ' | '.join(shown) + ' |',
                '| --- |' + ' --- |' * len(shown)]
        for c in cells:
            entries = []
            for method in shown:
                r = rows.get((c['name'], method))
                entries.append('-' if r is None else
                               f'{f(r["success_rate"], pct=True)}, '
                               f'{f(r["time_to_2m_ratio"]["median"])}, '
                               f'{f(r["final_distance_m"]["median"])}')
            out.append(f'| {labels[c["name"]]} | ' + ' | '.join(entries) + ' |')
    return out


def _recommendation(res: dict) -> List[str]:
    rec = res.get('recommendation')
    if not rec:
        return []
    out = ['## Recommendation', '']
    out += rec['lines']
    out.append('')
    return out


def write_report(res: dict, path: Path, update_parts: Optional[List[int]] = None) -> None:
    """
    Write the Markdown report of ``res`` to ``path``.

    With ``update_parts`` (``bench --update``) and an existing report, only the sections of
    those parts (and the header, and the recommendation when part 1 or 2 ran) are
    rewritten; every other section keeps its text as it stands, so a part reported by hand
    or from another run is not lost.
    """
    lines = _header(res)
    sections: List[tuple] = []
    if 'part1' in res and 1 in res['parts']:
        sections.append((1, _part1(res, path)))
    if 'part1' in res and 2 in res['parts']:
        sections.append((2, _part2(res, path)))
    if 'part3' in res:
        sections.append((3, _part3(res)))
    elif 'part3c' in res:
        sections.append((3, ['## 3. Compute cost', ''] + _part3c(res)))
    for n, key, render in ((4, 'part4', _part4), (5, 'part5', lambda r, _: _part5(r)),
                           (6, 'part6', _part6), (7, 'part7', _part7)):
        if key in res:
            sections.append((n, render(res, path)))
    rec = _recommendation(res)
    if rec:
        sections.append((RECOMMENDATION, rec))
    if update_parts is not None and path.exists():
        wanted = set(update_parts)
        if wanted & {1, 2}:
            wanted.add(RECOMMENDATION)
        fresh = {n: body for n, body in sections if n in wanted}
        sections = splice_sections(path.read_text(encoding='utf-8').splitlines(), fresh)
    for _, body in sections:
        lines += body
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')


RECOMMENDATION = 99   # the recommendation's place among the numbered parts


def section_key(heading: str) -> Optional[int]:
    """Return the part number of a ``## N. ...`` heading (99: Recommendation), else None."""
    title = heading[3:].strip()
    if title.startswith('Recommendation'):
        return RECOMMENDATION
    number = title.split('.', 1)[0]
    return int(number) if number.isdigit() else None


def splice_sections(old: List[str], fresh: Dict[int, List[str]]) -> List[tuple]:
    """
    Return ``(key, lines)`` sections: ``old``'s below its header, ``fresh`` replacing its own.

    A section runs from its ``## `` heading to the next; a fresh section the old report
    does not have goes in the order of the part numbers. Within a replaced section the old
    ``### `` subsections the fresh one does not write survive (see ``merge_subsections``).
    """
    out: List[tuple] = []
    key: Optional[int] = None
    body: Optional[List[str]] = None
    for line in old:
        if line.startswith('## '):
            if body is not None:
                out.append((key, body))
            key, body = section_key(line), [line]
        elif body is not None:
            body.append(line)
    if body is not None:
        out.append((key, body))
    out = [(k, merge_subsections(b, fresh[k]) if k in fresh else b) for k, b in out]
    have = {k for k, _ in out}
    for k in sorted(set(fresh) - have):
        at = next((i for i, (other, _) in enumerate(out)
                   if other is not None and other > k), len(out))
        out.insert(at, (k, fresh[k]))
    return out


def _subsections(body: List[str]) -> Tuple[List[str], List[Tuple[str, List[str]]]]:
    """Split a section into the lines before its first ``### `` heading and its subsections."""
    head: List[str] = []
    subs: List[Tuple[str, List[str]]] = []
    for line in body:
        if line.startswith('### '):
            subs.append((line, [line]))
        elif subs:
            subs[-1][1].append(line)
        else:
            head.append(line)
    return head, subs


def merge_subsections(old: List[str], fresh: List[str]) -> List[str]:
    """
    Return ``fresh`` with the subsections of ``old`` that ``fresh`` does not write.

    A rerun rewrites the subsections it generates (matched by their heading line) and keeps
    every other ``### `` subsection of the old section, hand-written measurements and the
    subsections of the part's other runs (``--latency-only`` writes 3c alone), each where it
    stood relative to the generated ones; the section's lines before its first subsection
    are the fresh ones.
    """
    head, fresh_subs = _subsections(fresh)
    _, old_subs = _subsections(old)
    order = [heading for heading, _ in fresh_subs]
    by_heading = dict(fresh_subs)
    out = list(head)
    done: Set[str] = set()

    def emit_fresh_through(heading: str) -> None:
        for h in order[:order.index(heading) + 1]:
            if h not in done:
                out.extend(by_heading[h])
                done.add(h)

    for heading, lines in old_subs:
        if heading in by_heading:
            emit_fresh_through(heading)
        else:
            out.extend(lines)
    if order:
        emit_fresh_through(order[-1])
    return out


def recommendation(res: dict) -> Optional[dict]:
    """State the defaults the measurements support, with the numbers behind them."""
    if 'part1' not in res:
        return None
    cells = res['part1']['cells']
    lines = []
    best: Dict[str, tuple] = {}
    for motion in MOTIONS:
        cands = []
        for m2, preset in CELLS:
            if m2 != motion:
                continue
            for strategy in STRATEGIES:
                s = cells[cell_key(motion, preset)]['strategies'][strategy]
                med = s['terminal_error_m']['median']
                cands.append((-(s['success_rate'] or 0.0), med if med is not None else 1e9,
                              preset, strategy, s))
        cands.sort(key=lambda c: (c[0], c[1]))
        top = cands[0]
        best[motion] = (top[2], top[3])
        lines.append(f'- {motion}: best cell `{top[2]}` / `{top[3]}`: success '
                     f'{f(top[4]["success_rate"], pct=True)}, median terminal error '
                     f'{f(top[4]["terminal_error_m"]["median"], 3)} m.')
    rj = {m: cells[cell_key(m, 'recommended')]['strategies']['joint'] for m in MOTIONS}
    pj = {m: cells[cell_key(m, 'paper')]['strategies']['joint'] for m in MOTIONS}
    head = ('Defaults (config/): strategy joint, lambda_mode text, c = 1, zigzag switching '
            '(60 deg), random-walk EKF with q = 0.01 m^2/s; robust stop for the stationary '
            'source and never-stop for tracking. Measured: recommended joint succeeds in ' +
            ', '.join(f'{m} {f(rj[m]["success_rate"], pct=True)}' for m in MOTIONS) +
            ' of seeds; the paper read literally (joint) in ' +
            ', '.join(f'{m} {f(pj[m]["success_rate"], pct=True)}' for m in MOTIONS) + '.')
    same = res.get('joint_equals_est', {})
    rec_same = [v for k, v in same.items() if k.endswith('recommended')]
    if rec_same and min(rec_same) >= 0.9:
        head += (' In this isotropic field joint with the text lambda reproduces est run for '
                 'run (identical in ' + ', '.join(f'{k} {f(v, pct=True)}'
                                                  for k, v in same.items()
                                                  if k.endswith('recommended')) +
                 ' of seeds), so the default is est in effect, and keeps joint only for '
                 'fields where d_info and d_est differ.')
    return {'best': best, 'lines': [head, ''] + lines}
