"""MPC: prediction model, agreement with an independent solution and across solvers,
path following without neighbours, infeasible ORCA sets and solver failures."""

import math

import numpy as np
import pytest

from bullet_swarm import scenario
from bullet_swarm.sim import loop as sim
from bullet_swarm.config import MPCConfig
from bullet_swarm.sim.metrics import SLACK_ACTIVE_MPS
from bullet_swarm.method.mpc import (AgentMPC, SwarmMPC,
                              prediction_matrices)

N, M = 10, 7


def test_prediction_matches_double_integrator():
    """The condensed maps equal stepping x(k+1) = A x(k) + B u(k) with the exact ZOH A, B."""
    dt = 0.05
    gp, gv = prediction_matrices(dt, N)
    a = np.array([[1, dt], [0, 1]])
    b = np.array([dt ** 2 / 2, dt])
    rng = np.random.default_rng(0)
    u = rng.normal(size=N)
    x = np.array([0.3, -0.2])
    for k in range(N):
        x = a @ x + b * u[k]
        assert x[0] == pytest.approx(0.3 + (k + 1) * dt * -0.2 + gp[k] @ u, abs=1e-14)
        assert x[1] == pytest.approx(-0.2 + gv[k] @ u, abs=1e-14)


def unconstrained_solution(x0, x_ref, u_prev, dt=0.05, n=N):
    """Minimise the MPC cost with numpy least squares, states simulated explicitly."""
    gp, gv = prediction_matrices(dt, n)
    # Build cost as || W (F u − r) ||² with u = [u_x(0..N−1), u_y, u_z] stacked per axis.
    big_rows, big_rhs = [], []
    for axis in range(3):
        sel = np.zeros((n, 3 * n))
        sel[:, axis * n:(axis + 1) * n] = np.eye(n)
        p_free = x0[axis] + np.arange(1, n + 1) * dt * x0[3 + axis]
        big_rows += [gp @ sel, gv @ sel, sel]
        big_rhs += [x_ref[:, axis] - p_free, x_ref[:, 3 + axis] - x0[3 + axis], np.zeros(n)]
        diff = np.eye(n) - np.eye(n, k=-1)
        big_rows.append(diff @ sel)
        r = np.zeros(n)
        r[0] = u_prev[axis]
        big_rhs.append(r)
    a = np.vstack(big_rows)
    b = np.concatenate(big_rhs)
    u = np.linalg.lstsq(a, b, rcond=None)[0]
    return np.array([u[0], u[n], u[2 * n]])


def random_problem(rng, with_rows=True, dims=2):
    x0 = np.r_[rng.normal(0, 0.5, 3), rng.normal(0, 0.1, 3)]
    x_ref = np.column_stack([x0[:3] + np.outer(np.arange(1, N + 1) * 0.05, rng.normal(0, 0.1, 3)),
                             np.tile(rng.normal(0, 0.1, 3), (N, 1))])
    nrm = rng.normal(size=(N, M, dims))
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    # Offsets below n·v0 keep u = 0 (v(k) = v0) strictly feasible: the hard ORCA set is not
    # empty, while the reference (random) pushes against many rows.
    off = (nrm @ x0[3:3 + dims] - rng.uniform(0.002, 0.05, (N, M)) if with_rows
           else np.full((N, M), np.nan))
    return x0, x_ref, nrm, off, rng.normal(0, 0.2, 3)


def test_qp_without_active_constraints_equals_least_squares():
    mpc = AgentMPC(MPCConfig(u_max_mps2=100.0, v_max_mps=20.0), dims=2)
    rng = np.random.default_rng(1)
    for _ in range(10):
        x0, x_ref, nrm, off, u_prev = random_problem(rng, with_rows=False)
        res = mpc.solve(x0, x_ref, nrm, off, u_prev)
        np.testing.assert_allclose(res.u_mps2, unconstrained_solution(x0, x_ref, u_prev),
                                   atol=1e-8)


@pytest.mark.parametrize("solver", ["daqp", "batched", "osqp", "piqp", "qpoases", "proxqp"])
@pytest.mark.parametrize("dims", [2, 3])
def test_qp_solvers_agree_with_ipopt(solver, dims):
    ipopt = AgentMPC(MPCConfig(solver="ipopt"), dims=dims)
    qp = AgentMPC(MPCConfig(solver=solver), dims=dims)
    rng = np.random.default_rng(2)
    active = 0
    for _ in range(15):
        prob = random_problem(rng, dims=dims)
        a, b = ipopt.solve(*prob), qp.solve(*prob)
        assert a.success and b.success
        np.testing.assert_allclose(b.u_mps2, a.u_mps2, atol=1e-4)
        assert b.slack_max_mps < SLACK_ACTIVE_MPS and a.slack_max_mps < SLACK_ACTIVE_MPS
        g, a_nz, lba, uba = qp.problem_data(*prob)
        z = np.concatenate([b.u_plan_mps2.ravel(), np.zeros(qp.n_slack)])
        rows = qp.constraint_values(a_nz, z)[3 * N:]
        active += int(np.sum(np.abs(rows - lba[3 * N:]) < 1e-6))
    assert active > 10  # the random ORCA rows really constrained the solutions


def test_orca_rows_are_respected():
    """Every planned velocity satisfies its ORCA rows (the constraint acts on v(k), k=1..N)."""
    mpc = AgentMPC(MPCConfig(), dims=2)
    rng = np.random.default_rng(4)
    for _ in range(10):
        x0, x_ref, nrm, off, u_prev = random_problem(rng)
        res = mpc.solve(x0, x_ref, nrm, off, u_prev)
        v = x0[3:] + 0.05 * np.cumsum(res.u_plan_mps2, axis=0)  # v(1..N)
        assert np.all(np.einsum("kmd,kd->km", nrm, v[:, :2]) >= off - 1e-6)
        assert np.all(np.abs(v) <= 0.5 + 1e-6)
        assert np.all(np.abs(res.u_plan_mps2) <= 1.0 + 1e-9)


@pytest.mark.parametrize("solver", ["daqp", "batched"])
def test_infeasible_orca_set_returns_a_command_and_is_counted(solver):
    mpc = AgentMPC(MPCConfig(solver=solver), dims=2)
    nrm = np.zeros((N, M, 2))
    off = np.full((N, M), np.nan)
    # v_x >= 0.3 and −v_x >= 0.3 cannot both hold.
    nrm[:, 0], off[:, 0] = [1.0, 0.0], 0.3
    nrm[:, 1], off[:, 1] = [-1.0, 0.0], 0.3
    x0 = np.zeros(6)
    x_ref = np.zeros((N, 6))
    res = mpc.solve(x0, x_ref, nrm, off, np.zeros(3))
    assert res.success
    assert np.all(np.isfinite(res.u_mps2))
    assert res.slack_max_mps > SLACK_ACTIVE_MPS
    # The L1 slack is exact: the smallest relaxation, 0.3 m/s, and no more.
    assert res.slack_max_mps == pytest.approx(0.3, abs=1e-4)


def test_solver_failure_brakes_and_is_reported(monkeypatch):
    mpc = AgentMPC(MPCConfig(solver="daqp"), dims=2)

    def fail():
        raise RuntimeError("simulated solver crash")

    monkeypatch.setattr(mpc, "_evaluate", fail)
    x0 = np.array([0, 0, 1, 0.02, -0.3, 0.0])
    res = mpc.solve(x0, np.zeros((N, 6)))
    assert not res.success
    # Brake: cancel the velocity in one step where the acceleration bound allows it.
    np.testing.assert_allclose(res.u_mps2, [-0.4, 1.0, 0.0])


def circle_field(p_xy, k_f, v_r=0.1, radius=1.0):
    """The field of §2.2 for a fixed circle about the origin, written out (not field.py):
    convergence −G ∇D plus circulation H T, |Φ| = v_r."""
    r = math.hypot(*p_xy)
    dist = r - radius
    g = 2.0 / math.pi * math.atan(k_f * dist)
    return v_r * (-g * p_xy / r + math.sqrt(1.0 - g * g) * np.array([-p_xy[1], p_xy[0]]) / r)


def steady_offset(k_f, v_r=0.1, radius=1.0, dt=0.05):
    """The offset δ outside a circle at which an agent circulates for good: an independent
    model of the closed loop, from the least-squares MPC above and the field written out.

    In steady circulation at radius R + δ and speed v the command is the centripetal
    acceleration v²/(R + δ), constant, so u(−1) = u(0): the MPC's first input is linear,
    u(0) = L(x0, x̂) + K_u u(−1), hence u = L / (1 − K_u). x̂ is the field integrated from the
    agent over the horizon (§2.4). δ and v solve: inward u = v²/(R + δ), tangential u = 0."""
    from scipy.optimize import fsolve
    k_u = unconstrained_solution(np.zeros(6), np.zeros((N, 6)), np.array([1.0, 0, 0]))[0]

    def residual(x):
        delta, v = x
        p = np.array([radius + delta, 0.0])
        ref, p_hat = [], p.copy()
        for _ in range(N):
            p_hat = p_hat + dt * circle_field(p_hat, k_f, v_r, radius)
            ref.append(np.r_[p_hat, 0.0, circle_field(p_hat, k_f, v_r, radius), 0.0])
        u = unconstrained_solution(np.r_[p, 0.0, 0.0, v, 0.0], np.array(ref), np.zeros(3))
        u = u / (1.0 - k_u)
        return [-u[0] - v * v / (radius + delta), u[1]]

    return float(fsolve(residual, [0.02, v_r])[0])


@pytest.mark.parametrize("k_f", [5.0, 30.0])
def test_single_agent_settles_where_the_mpc_and_the_field_balance(k_f):
    """With no neighbours the agent follows the paper's curve at the offset the closed loop
    predicts (docs/method.md §8.3): with Q = R = I the MPC trades the centripetal acceleration
    v_r²/R against velocity error, and settles outside the loop where the field's inward pull
    balances that trade: 6 cm at k_f = 5 1/m, 1.6 cm at k_f = 30 (the scenarios' value).

    The prediction (:func:`steady_offset`) is for a planar circle of radius 1 m. The paper's
    curve is that circle plus a y-wobble growing as sin(ωt): by t = 60 s its curvature ranges
    over 0.979-1.042 /m (computed below), and the offset, set by the centripetal acceleration,
    moves with it; ±10 % covers that ±4 % and the lag of following it. The agent starts on the
    curve; near it the field pulls back at (2/π)·k_f·v_r per metre of offset, a time constant
    of π/(2 k_f v_r) = 3.1 s at k_f = 5: after 20 s (over six of them) it has settled."""
    sc = scenario.from_dict({"duration_s": 60.0, "curve": {"kind": "paper"},
                             "agents": {"count": 1, "s0": [0.3]},
                             "avoidance": {"method": "none"}, "field": {"k_f_per_m": k_f},
                             "video": {"enabled": False}})
    r = sim.simulate(sc, progress=False)
    t, d = r.log["t_s"], r.log["curve_distance_m"][:, 0]
    s = np.linspace(0.0, 2 * np.pi, 20001)
    wobble = 0.2 * math.sin(0.002 * math.pi * 60.0)
    c_s = np.stack([-np.sin(s), 2 * wobble * np.cos(2 * s), -np.cos(s)], axis=1)
    c_ss = np.stack([-np.cos(s), -4 * wobble * np.sin(2 * s), np.sin(s)], axis=1)
    kappa = np.linalg.norm(np.cross(c_s, c_ss), axis=1) / np.linalg.norm(c_s, axis=1) ** 3
    assert 0.96 < kappa.min() and kappa.max() < 1.05
    delta = steady_offset(k_f)
    assert delta == pytest.approx({5.0: 0.06, 30.0: 0.016}[k_f], rel=0.05)  # §8.3's figures
    settled = d[t > 20.0]
    assert 0.9 * delta < settled.min() and settled.max() < 1.1 * delta, (delta, settled.min(),
                                                                         settled.max())
    assert r.summary["solver_failures"] == 0


def test_batched_problem_data_equals_one_agent_at_a_time():
    mpc = AgentMPC(MPCConfig(), dims=2)
    rng = np.random.default_rng(9)
    probs = [random_problem(rng) for _ in range(5)]
    batch = mpc.problem_data(*(np.stack([pr[j] for pr in probs]) for j in range(5)))
    for i, pr in enumerate(probs):
        for got, want in zip(batch, mpc.problem_data(*pr)):
            np.testing.assert_allclose(got[i], want, rtol=1e-13, atol=1e-15)


def swarm_problems(rng, n, ticks):
    """``ticks`` batches of n random problems (arrays with a leading agent axis)."""
    return [tuple(np.stack(parts) for parts in zip(*(random_problem(rng) for _ in range(n))))
            for _ in range(ticks)]


@pytest.mark.parametrize("solver", ["daqp", "batched"])
@pytest.mark.parametrize("threads", [1, 2])
def test_swarm_solve_equals_separate_agent_solves(threads, solver):
    """The mapped (or batched) solve, serial or on threads, gives each agent exactly what its
    own AgentMPC gives, tick after tick (so warm starts are carried per agent, not mixed)."""
    n = 5
    swarm = SwarmMPC(MPCConfig(solver=solver), n, dims=2, threads=threads)
    agents = [AgentMPC(MPCConfig(solver=solver), dims=2) for _ in range(n)]
    for x0, x_ref, nrm, off, u_prev in swarm_problems(np.random.default_rng(11), n, 4):
        res = swarm.solve(x0, x_ref, nrm, off, u_prev)
        for i, agent in enumerate(agents):
            alone = agent.solve(x0[i], x_ref[i], nrm[i], off[i], u_prev[i])
            np.testing.assert_allclose(res.u_mps2[i], alone.u_mps2, rtol=0, atol=1e-12)
            np.testing.assert_allclose(res.u_plan_mps2[i], alone.u_plan_mps2, rtol=0, atol=1e-12)
            assert res.slack_max_mps[i] == pytest.approx(alone.slack_max_mps, abs=1e-12)
            assert res.success[i] and alone.success


def test_swarm_failures_brake_only_the_agents_that_failed(monkeypatch):
    n = 4
    swarm = SwarmMPC(MPCConfig(solver="daqp"), n, dims=2)
    x0, x_ref, nrm, off, u_prev = swarm_problems(np.random.default_rng(12), n, 1)[0]
    good = swarm.solve(x0, x_ref, nrm, off, u_prev)
    brake = np.clip(-x0[:, 3:] / 0.05, -1.0, 1.0)

    # 1. A solution that violates its constraints (here: NaN) counts as a failure.
    real = swarm._evaluate

    def corrupt_agent_1():
        real()
        swarm._Z[1] = np.nan

    monkeypatch.setattr(swarm, "_evaluate", corrupt_agent_1)
    res = swarm.solve(x0, x_ref, nrm, off, u_prev)
    assert res.success.tolist() == [True, False, True, True]
    np.testing.assert_allclose(res.u_mps2[1], brake[1])
    np.testing.assert_allclose(res.u_mps2[[0, 2, 3]], good.u_mps2[[0, 2, 3]], atol=1e-9)

    # 2. The mapped call raises: each agent is solved alone, and only agent 2's solver fails.
    def crash():
        raise RuntimeError("simulated solver crash")

    monkeypatch.setattr(swarm, "_evaluate", crash)
    calls = []
    real_one = swarm.agent._evaluate

    def fail_third():
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("simulated solver crash")
        real_one()

    monkeypatch.setattr(swarm.agent, "_evaluate", fail_third)
    res = swarm.solve(x0, x_ref, nrm, off, u_prev)
    assert res.success.tolist() == [True, True, False, True]
    np.testing.assert_allclose(res.u_mps2[2], brake[2])
    assert np.all(np.isfinite(res.u_mps2))


def test_spare_threads_leaves_the_renderer_its_core(monkeypatch):
    import os

    from bullet_swarm.method.mpc import spare_threads
    from bullet_swarm.method.solvers import DAQP, IPOPT
    monkeypatch.setattr(os, "getloadavg", lambda: (1.0, 1.0, 1.0))  # this process alone
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert spare_threads(8, DAQP) == 2
    assert spare_threads(8, DAQP, busy_cores=1) == 1
    assert spare_threads(1, DAQP) == 1          # at most one thread per agent
    assert spare_threads(8, IPOPT) == 1         # MUMPS is not thread-safe
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(64)), raising=False)
    assert spare_threads(8, DAQP) == 4
    with pytest.raises(ValueError):
        SwarmMPC(MPCConfig(solver="ipopt"), 2, threads=2)


def test_spare_threads_leave_the_cores_others_hold(monkeypatch):
    """With another CPU-bound process (load 2 on 2 CPUs: it and this one) one thread; on 8
    CPUs with load 4.4, 8 - 3 = 5, capped at 4; the load is not trusted to go below 0."""
    import os

    from bullet_swarm.method.mpc import spare_threads
    from bullet_swarm.method.solvers import DAQP
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(os, "getloadavg", lambda: (2.0, 0.5, 0.5))
    assert spare_threads(8, DAQP) == 1
    monkeypatch.setattr(os, "getloadavg", lambda: (9.0, 9.0, 9.0))
    assert spare_threads(8, DAQP) == 1
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: set(range(8)), raising=False)
    monkeypatch.setattr(os, "getloadavg", lambda: (4.4, 1.0, 1.0))
    assert spare_threads(8, DAQP) == 4
    monkeypatch.setattr(os, "getloadavg", lambda: (6.6, 1.0, 1.0))
    assert spare_threads(8, DAQP) == 2
    monkeypatch.setattr(os, "getloadavg", lambda: (0.0, 0.0, 0.0))
    assert spare_threads(8, DAQP) == 4


@pytest.mark.parametrize("slower", ["threads", "serial"])
def test_threads_measured_slower_than_one_are_dropped(monkeypatch, slower):
    """Over its first ticks a swarm on threads times both ways in turn and keeps the faster
    (a clock that each way advances by its own cost: the threads twice the serial's, or
    half); every tick's commands are those of the agents solved alone."""
    from bullet_swarm.method import mpc as mpc_mod
    n = 5
    swarm = SwarmMPC(MPCConfig(solver="daqp"), n, dims=2, threads=2)
    agents = [AgentMPC(MPCConfig(solver="daqp"), dims=2) for _ in range(n)]
    now = [0.0]
    cost = {0: 2.0 if slower == "serial" else 1.0, 1: 2.0 if slower == "threads" else 1.0}
    ran = []

    def costing(i, real):
        def run():
            ran.append(i)
            now[0] += cost[i]
            real()
        return run

    swarm._bound = [(buf, costing(i, ev)) for i, (buf, ev) in enumerate(swarm._bound)]
    swarm._evaluate = swarm._bound[-1][1]
    monkeypatch.setattr(mpc_mod.time, "perf_counter", lambda: now[0])
    ticks = 2 * mpc_mod.TRIAL_TICKS + 3
    for x0, x_ref, nrm, off, u_prev in swarm_problems(np.random.default_rng(13), n, ticks):
        res = swarm.solve(x0, x_ref, nrm, off, u_prev)
        for i, agent in enumerate(agents):
            alone = agent.solve(x0[i], x_ref[i], nrm[i], off[i], u_prev[i])
            np.testing.assert_allclose(res.u_mps2[i], alone.u_mps2, rtol=0, atol=1e-12)
    trial = ran[:2 * mpc_mod.TRIAL_TICKS]
    assert trial.count(0) == trial.count(1) == mpc_mod.TRIAL_TICKS
    kept = 0 if slower == "threads" else 1
    assert set(ran[2 * mpc_mod.TRIAL_TICKS:]) == {kept}
    assert swarm.threads == (1 if slower == "threads" else 2)


# ---------------------------------------------------------------- the batched solver
# Today's solver, DAQP through CasADi, stops at its primal tolerance (1e-6 m/s on a row; its
# solutions violate rows by up to 7.5e-7 m/s on swarm_1024's first 10 s). A row's velocity
# moves by T_s·u per step, so such a violation moves the planned inputs by up to ~1e-6 / T_s
# = 2e-5 m/s² (1.6e-5 observed there). The batched solver holds every row to qp.TOL = 1e-9
# m/s: against DAQP asked for 1e-11 the plans agree to 1e-7 m/s².
TODAY_TOL_MPS2 = 1e-4
TIGHT_TOL_MPS2 = 1e-7
SLACK_TOL_MPS = 1e-5  # slacks: a row's value, DAQP's 1e-6 tolerance with margin


def crowd(rng, n, dims, spread_m, speed_mps=0.3):
    """n agents in a spread_m square (3D: 0.3 m of height), random velocities and
    references, and the ORCA rows the avoidance method really builds from their geometry:
    dense spreads make rows bind and ORCA sets infeasible (slack), sparse ones leave agents
    free."""
    from bullet_swarm import registry
    from bullet_swarm.config import AvoidanceConfig
    p = np.c_[rng.uniform(0, spread_m, (n, 2)), 1.0 + rng.uniform(0, 0.3 * (dims == 3), (n, 1))]
    v = rng.normal(0, speed_mps, (n, 3)) * [1.0, 1.0, 0.2]
    v[:n // 10, 0] = 0.7  # a tenth above v_max: the widened velocity bounds
    rows = registry.AVOIDANCE.get(f"orca{dims}d").rows(p, v, AvoidanceConfig(), 0.1, N, 0.05)
    goal = rng.normal(0, 0.4, (n, 3))
    lead = 0.05 * np.arange(1, N + 1)[None, :, None]
    x_ref = np.concatenate([p[:, None] + lead * goal[:, None],
                            np.broadcast_to(goal[:, None], (n, N, 3))], axis=2)
    return np.c_[p, v], x_ref, rows.normals, rows.offsets, rng.normal(0, 0.3, (n, 3))


@pytest.fixture(scope="module")
def crowds():
    """Batches of 200 agents, 2D and 3D rows, dense to sparse."""
    rng = np.random.default_rng(21)
    return [(dims, crowd(rng, 200, dims, spread)) for dims in (2, 3) for spread in (3, 8, 25)]


@pytest.fixture
def tight_daqp():
    """DAQP through CasADi asked for a primal tolerance of 1e-11 (registered for the test)."""
    import bullet_swarm as bs
    from bullet_swarm import registry
    bs.register_solver("daqp_tight_test", bs.Solver("daqp", options={"daqp": {
        "primal_tol": 1e-11}}), replace=True)
    yield "daqp_tight_test"
    registry.SOLVERS.unregister("daqp_tight_test")


def disagreement(a, b) -> float:
    """Largest difference of two swarm results' planned inputs, m/s²."""
    return float(np.abs(a.u_plan_mps2 - b.u_plan_mps2).max())


def test_batched_solver_gives_todays_commands(crowds):
    """Same commands, plans and slacks as DAQP (today's solver) to its tolerance, over
    batches where every case occurs: agents left free by their rows (the box-free optimum,
    checked against its own closed form), rows that bind, infeasible ORCA sets (slack) and
    velocities above v_max."""
    statuses, slacks = [], []
    for dims, prob in crowds:
        today = SwarmMPC(MPCConfig(solver="daqp"), 200, dims=dims).solve(*prob)
        new = SwarmMPC(MPCConfig(solver="batched"), 200, dims=dims)
        got = new.solve(*prob)
        assert got.success.all() and today.success.all()
        assert disagreement(got, today) <= TODAY_TOL_MPS2
        np.testing.assert_allclose(got.slack_max_mps, today.slack_max_mps, atol=SLACK_TOL_MPS)
        numbers = new.agent.qp_numbers(*prob)
        z, status = new.batch.solve(*numbers)
        free = status == 0
        h_u = new.agent._H[:3 * N, :3 * N]
        closed = -np.linalg.solve(h_u, numbers[0][free, :3 * N].T).T
        np.testing.assert_allclose(z[free, :3 * N], closed, rtol=0, atol=1e-12)
        statuses.append(status)
        slacks.append(got.slack_max_mps)
    status, slack = np.concatenate(statuses), np.concatenate(slacks)
    assert (status == 0).mean() > 0.1 and (status > 5).mean() > 0.3  # both paths exercised
    assert (slack > SLACK_ACTIVE_MPS).mean() > 0.2 and (slack == 0).mean() > 0.2


def test_batched_numbers_equal_the_reference(crowds):
    """The batched solver's numbers (empty slots left NaN) are qp_numbers' (the CasADi
    path's)."""
    empty = []
    for dims, prob in crowds:
        mpc = AgentMPC(MPCConfig(solver="batched"), dims=dims)
        ref, fast = mpc.qp_numbers(*prob), mpc.batched_numbers(*prob)
        for a, b in zip(fast[:3], ref[:3]):
            np.testing.assert_array_equal(a, b)
        used = np.isfinite(prob[3])
        empty.append(1.0 - used.mean())
        np.testing.assert_array_equal(fast[4][used], ref[4][used])
        np.testing.assert_array_equal(fast[3][used], ref[3][used])
        assert np.isnan(fast[4][~used]).all()
    assert max(empty) > 0.1  # empty slots occur


def test_the_linear_term_row_by_row_is_the_whole_product():
    """The cost's linear term (``qp_numbers``' g), taken row by row (so that OpenBLAS does not
    spread a 1024-row product over threads), is the (b, 3N) @ (3N, 3N) products of its
    definition built here from ``prediction_matrices`` and the config's weights, to rounding,
    for a swarm of 1024 and of 3."""
    rng = np.random.default_rng(7)
    config = MPCConfig(solver="batched")
    mpc = AgentMPC(config, dims=2)
    n, dt = config.N, config.T_s
    gp, gv = prediction_matrices(dt, n)
    sp, sv = np.kron(gp, np.eye(3)), np.kron(gv, np.eye(3))
    qp_w, qv_w = np.tile(config.Q[:3], n), np.tile(config.Q[3:], n)
    lead_s = np.repeat(np.arange(1, n + 1) * dt, 3)
    for b in (1024, 3):
        x0 = rng.normal(0.0, 1.0, (b, 6))
        x_ref = rng.normal(0.0, 1.0, (b, n, 6))
        u_prev = rng.normal(0.0, 1.0, (b, 3))
        normals = np.zeros((b, n, 1, 2))
        offsets = np.full((b, n, 1), np.nan)
        got = mpc.qp_numbers(x0, x_ref, normals, offsets, u_prev)[0]
        p_free = np.tile(x0[:, :3], n) + lead_s * np.tile(x0[:, 3:], n)
        ep = p_free - x_ref[:, :, :3].reshape(b, -1)
        ev = np.tile(x0[:, 3:], n) - x_ref[:, :, 3:].reshape(b, -1)
        want = 2 * (np.einsum("bi,i,ij->bj", ep, qp_w, sp)
                    + np.einsum("bi,i,ij->bj", ev, qv_w, sv))
        want[:, :3] -= 2 * np.asarray(config.dR, float) * u_prev
        assert got.shape == (b, 3 * n + mpc.n_slack)
        np.testing.assert_allclose(got[:, :3 * n], want, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(got[:, 3 * n:], config.slack_l1)


def test_the_compiled_row_check_judges_as_rows_hold(crowds):
    """BatchQP.rows_hold (C) against AgentMPC.rows_hold (numpy) on the crowds' batched
    numbers: the solver's own solutions (all hold), then each broken a different way per
    agent (an input beyond u_max, a velocity change beyond its bound, a negative slack, an
    ORCA row short of its bound, a NaN or an inf in z, a NaN row where the bound is finite)
    and nudged by a hair either side of the tolerance: the same verdict for every agent,
    with 2D and 3D rows and without rows."""
    from bullet_swarm.method.mpc import FEASIBILITY_TOL as tol
    rng = np.random.default_rng(5)
    for dims, prob in [*crowds, (0, crowds[0][1])]:
        mpc = AgentMPC(MPCConfig(solver="batched"), dims=dims)
        numbers = mpc.batched_numbers(*prob)
        z, status = mpc.batch.solve(*numbers)
        assert (status >= 0).all()
        verdicts = []
        for trial in range(8):
            bad = z.copy()
            b = len(bad)
            pick = rng.integers(0, mpc.n_u, b)
            rows = np.arange(b)
            if trial == 1:
                bad[rows, pick] = mpc.config.u_max_mps2 + tol * rng.choice([0.5, 2.0], b)
            elif trial == 2:
                bad[rows, pick] += rng.choice([-1, 1], b) * rng.uniform(0.0, 0.5, b)
            elif trial == 3 and mpc.n_slack:
                bad[rows, mpc.n_u + rng.integers(0, mpc.n_slack, b)] = -tol * rng.choice(
                    [0.5, 2.0], b)
            elif trial == 4 and mpc.n_slack:
                bad[:, mpc.n_u:] -= rng.uniform(0.0, 0.2, (b, mpc.n_slack))
            elif trial == 5:
                bad[rows[::3], pick[::3]] = np.nan
                bad[rows[1::3], pick[1::3]] = np.inf
            elif trial == 6 and mpc.n_slack:
                low = numbers[4].copy()
                low[np.isnan(low)] = 0.0                     # empty slots' bounds finite
                nrm = numbers[3].copy()
                nrm[rows[::2], 0, 0, 0] = np.nan              # a NaN row on a finite bound
                got = mpc.batch.rows_hold(bad, numbers[1], numbers[2], nrm, low, tol)
                want = mpc.rows_hold(bad, numbers[1], numbers[2], nrm, low)
                np.testing.assert_array_equal(got, want)
                verdicts.append(want)
                continue
            elif trial == 7:
                bad += rng.normal(0.0, tol, bad.shape)       # within a hair of the bounds
            got = mpc.batch.rows_hold(bad, *numbers[1:], tol)
            want = mpc.rows_hold(bad, *numbers[1:])
            np.testing.assert_array_equal(got, want)
            verdicts.append(want)
        assert verdicts[0].all()                             # the solver's own solutions
        assert not np.concatenate(verdicts).all()            # and broken ones were seen


def test_numbers_packed_in_place_are_casadi_data_packed(crowds):
    """SwarmMPC's one-step packing (pack_numbers) writes the P rows that casadi_data then
    pack write, with empty slots (inactive rows) and rows that bind; and without ORCA rows."""
    for dims, prob in [*crowds, (0, crowds[0][1])]:
        mpc = AgentMPC(MPCConfig(solver="daqp"), dims=dims)
        numbers = mpc.qp_numbers(*prob)
        b = len(numbers[0])
        z0 = np.random.default_rng(dims).normal(size=(b, mpc.solution_size))
        want, got = np.full((b, mpc.parameter_size), 7.0), np.full((b, mpc.parameter_size), -7.0)
        mpc.pack(want, *mpc.casadi_data(*numbers), z0)
        mpc.pack_numbers(got, *numbers, z0)
        np.testing.assert_array_equal(got, want)


def test_batched_solver_is_exact_against_a_tight_daqp(crowds, tight_daqp):
    for dims, prob in crowds:
        tight = SwarmMPC(MPCConfig(solver=tight_daqp), 200, dims=dims).solve(*prob)
        got = SwarmMPC(MPCConfig(solver="batched"), 200, dims=dims).solve(*prob)
        assert disagreement(got, tight) <= TIGHT_TOL_MPS2
        np.testing.assert_allclose(got.slack_max_mps, tight.slack_max_mps, atol=1e-9)


def test_the_comparison_catches_a_planted_disagreement(crowds):
    """The tolerance is not so loose that a wrong answer passes: rows moved by 2e-4 m/s
    (a fifth of a millimetre per second) give commands beyond it."""
    dims, prob = crowds[1]
    today = SwarmMPC(MPCConfig(solver="daqp"), 200, dims=dims).solve(*prob)
    x0, x_ref, normals, offsets, u_prev = prob
    planted = SwarmMPC(MPCConfig(solver="batched"), 200, dims=dims).solve(
        x0, x_ref, normals, offsets + 2e-4, u_prev)
    assert disagreement(planted, today) > 10 * TODAY_TOL_MPS2


def test_batched_results_do_not_depend_on_the_batch_the_order_or_the_threads(crowds,
                                                                             monkeypatch):
    """Each agent's solve reads only its own numbers: bit for bit the same alone, in another
    order, in halves or on two threads (same code, same inputs)."""
    from bullet_swarm.method import qp
    monkeypatch.setattr(qp, "MIN_PER_THREAD", 10)  # 200 agents split over the threads
    dims, prob = crowds[0]
    mpc = AgentMPC(MPCConfig(solver="batched"), dims=dims)
    numbers = mpc.qp_numbers(*prob)
    z, status = mpc.batch.solve(*numbers)
    order = np.random.default_rng(3).permutation(200)
    z_perm, _ = mpc.batch.solve(*(a[order] for a in numbers))
    np.testing.assert_array_equal(z_perm, z[order])
    z_half, _ = mpc.batch.solve(*(a[100:] for a in numbers))
    np.testing.assert_array_equal(z_half, z[100:])
    z_threads, _ = mpc.batched_solver(threads=2).solve(*numbers)
    np.testing.assert_array_equal(z_threads, z)
    z_again, status_again = mpc.batch.solve(*numbers)
    np.testing.assert_array_equal(z_again, z)
    np.testing.assert_array_equal(status_again, status)


def test_a_failed_batched_solve_falls_back_to_daqp_then_brakes(crowds, monkeypatch):
    """Agents the batched solver gives up on (here: after one step) are solved by DAQP, to
    today's commands; where DAQP fails too, they brake, and only they."""
    from bullet_swarm.method import qp
    dims, prob = crowds[0]
    today = SwarmMPC(MPCConfig(solver="daqp"), 200, dims=dims).solve(*prob)
    swarm = SwarmMPC(MPCConfig(solver="batched"), 200, dims=dims)
    monkeypatch.setattr(qp, "MAX_STEPS", 1)
    _, status = swarm.batch.solve(*swarm.agent.qp_numbers(*prob))
    gave_up = status < 0
    assert gave_up.sum() > 20
    got = swarm.solve(*prob)
    assert got.success.all()
    assert disagreement(got, today) <= TODAY_TOL_MPS2

    monkeypatch.setattr(swarm.agent, "evaluate", lambda packed: None)  # DAQP fails too
    res = swarm.solve(*prob)
    assert res.success.tolist() == (~gave_up).tolist()
    np.testing.assert_allclose(res.u_mps2[gave_up], swarm.agent.brake(prob[0][gave_up, 3:]))
    np.testing.assert_array_equal(res.u_mps2[~gave_up], got.u_mps2[~gave_up])


def test_batched_solver_needs_a_strictly_convex_problem(crowds, monkeypatch):
    """Without the slacks' quadratic weight the QP is not strictly convex: DAQP solves it
    instead, and says so."""
    from bullet_swarm.method import mpc
    monkeypatch.setattr(mpc, "_WARNED", set())  # said once per process
    dims, prob = crowds[0]
    config = MPCConfig(solver="batched", slack_l2=0.0)
    with pytest.warns(RuntimeWarning, match="slacks' quadratic weight"):
        swarm = SwarmMPC(config, 200, dims=dims)
    assert swarm.batch is None
    daqp = SwarmMPC(MPCConfig(slack_l2=0.0), 200, dims=dims)
    np.testing.assert_array_equal(swarm.solve(*prob).u_mps2, daqp.solve(*prob).u_mps2)


@pytest.mark.parametrize("threshold", ["measured", 16])
def test_auto_picks_by_swarm_size_with_the_explicit_solvers_commands(crowds, monkeypatch,
                                                                     threshold):
    """``auto`` (the default) is DAQP below the threshold and the batched solver from it:
    on each side the same plans as that solver named explicitly (bit for bit) and the other
    solver's to today's tolerance; a named solver is kept, and without a quadratic slack
    weight (the batched solver needs it) auto stays with DAQP. The measured threshold is 1
    agent (no size below it), so the sides are also checked around a threshold of 16."""
    from bullet_swarm.method import solvers
    from bullet_swarm.method.solvers import for_swarm
    if threshold != "measured":
        monkeypatch.setattr(solvers, "BATCHED_FROM_AGENTS", threshold)
    at = solvers.BATCHED_FROM_AGENTS
    below = at - 1
    assert for_swarm(MPCConfig(), at).solver == "batched"
    assert for_swarm(MPCConfig(), 1024).solver == "batched"
    if below < 1:  # no swarm below the threshold: check the sizes above it
        below = 200
    else:
        assert for_swarm(MPCConfig(), below).solver == "daqp"
    assert for_swarm(MPCConfig(solver="ipopt"), at).solver == "ipopt"
    assert for_swarm(MPCConfig(solver="daqp"), 1024).solver == "daqp"
    assert for_swarm(MPCConfig(slack_l2=0.0), at).solver == "daqp"
    dims, prob = crowds[0]
    below_solver = for_swarm(MPCConfig(), below).solver
    for n, chosen in ((below, below_solver), (at, "batched")):
        other = "daqp" if chosen == "batched" else "batched"
        part = tuple(np.asarray(a)[:n] for a in prob)
        auto = SwarmMPC(MPCConfig(), n, dims=dims)
        assert (auto.batch is not None) == (chosen == "batched")
        got = auto.solve(*part)
        same = SwarmMPC(MPCConfig(solver=chosen), n, dims=dims).solve(*part)
        np.testing.assert_array_equal(got.u_plan_mps2, same.u_plan_mps2)
        assert got.success.all()
        assert disagreement(got, SwarmMPC(MPCConfig(solver=other), n,
                                          dims=dims).solve(*part)) <= TODAY_TOL_MPS2
