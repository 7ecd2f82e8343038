"""``drake-aic reproduce stability --out docs/stability``: the stability maps and docs/stability.md.

Maps of the spectral radius of the closed loop linearized at the goal
(:mod:`drake_aic.analysis.stability`) for the paper's mass-spring-damper and for the Panda at its
tuned point, the Tables I–II cases marked on them, and the learned trajectories of two
Panda runs with updates drawn over the maps. The figures and CSV tables go into
``--out``; the report, ``stability.md`` beside that folder, is the template
``templates/stability.md`` filled with the numbers computed here.
"""

import json
import os
import time
from importlib import resources

import numpy as np

from drake_aic.analysis import stability as st
from drake_aic.analysis import stability_maps as sm
from drake_aic.config import json_safe, load_scenario
from drake_aic.experiments.figures import plt, save
from drake_aic.runs.targets import target_schedule

SIZE = 20  # points per map axis
MSD_TAU_INV = np.geomspace(0.1, 10.0, SIZE)
MSD_SIGMA_MU_INV = np.geomspace(0.02, 5.0, SIZE)
MSD_KAPPA_MU = np.geomspace(1.0, 200.0, SIZE)
MSD_KAPPA_A = np.geomspace(10.0, 5000.0, SIZE)
MSD_PID_SIGMA_O_INV = np.geomspace(0.005, 0.25, SIZE)  # τ⁻¹ = .inf: the PI limit
MSD_PID_SIGMA_O_PRIME_INV = np.geomspace(0.05, 2.0, SIZE)
PANDA_SIGMA_MU_INV = np.geomspace(0.02, 2.0, SIZE)
PANDA_TAU_INV = np.geomspace(0.25, 8.0, SIZE)
PANDA_SENSORY = np.geomspace(0.1, 20.0, 16)  # Σ_o⁻¹ and Σ_o'⁻¹ of the learning maps
LEARNING_CASES = (("aic.sigma_mu_inv", 0.5), ("aic.tau_inv", 3.0))  # the two runs that diverge without updates
CHECKPOINT_S = 1.0  # s between the linearizations along a run with updates
# The u-AIC (preset franka_dev) over its PD gains, and the MRAC (preset franka, adaptation frozen)
# over its feed-forward gains (one value on every joint), on the Panda.
UAIC_KP = np.geomspace(2.5, 250.0, SIZE)
UAIC_KD = np.geomspace(1.0, 100.0, SIZE)
MRAC_ALPHA1 = np.geomspace(0.2, 200.0, SIZE)
MRAC_ALPHA2 = np.geomspace(0.02, 20.0, SIZE)


def _jobs(base, grid):
    return st.grid_points(base, {k: list(map(float, v)) for k, v in grid.items()})


def _map_figure(panels, path, suptitle):
    """panels: (rows, x_key, y_key, title, draw(ax)) → one PNG with a map per panel."""
    fig, axes = plt.subplots(1, len(panels), figsize=(6.2 * len(panels), 4.8), squeeze=False)
    for ax, (rows, x_key, y_key, title, draw) in zip(axes[0], panels):
        xs, ys, rho = sm.radius_grid(rows, x_key, y_key)
        mesh = sm.plot_map(ax, xs, ys, rho, x_key, y_key)
        sm.colorbar(fig, mesh, ax)
        draw(ax)
        ax.set_title(title, fontsize=9)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="best", framealpha=0.8)
    fig.suptitle(suptitle + "  (black line: |λ| = 1; learner frozen at the point's values)", fontsize=9)
    save(fig, path)


def _points(ax, xy, marker, label, color="k"):
    xy = np.asarray(xy, float).reshape(-1, 2)
    ax.plot(xy[:, 0], xy[:, 1], marker, color=color, mfc="none", ms=8, mew=1.6, ls="none", label=label)


def _learned_path(run):
    """(t, mean Σ_o⁻¹, mean Σ_o'⁻¹, mean τ⁻¹) over joints along a run."""
    n = run.scenario.num_joints
    p = run.data["sensory_precision"]
    return run.data["t"], p[:n].mean(axis=0), p[n:].mean(axis=0), run.data["tau_inverse"].mean(axis=0)


def reproduce(out_dir: str, markdown_path: str, *, workers: int = 2) -> None:
    from drake_aic.experiments import msd as msd_experiments
    from drake_aic.experiments import panda as panda_experiments
    from drake_aic.runs.sweep import simulate_many

    start = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    msd = load_scenario("msd")
    msd_pid = load_scenario("msd", ["aic.tau_inv=.inf"])
    panda = load_scenario("panda")
    maps = {
        "msd_tau_sigma_mu": (msd, {"aic.tau_inv": MSD_TAU_INV, "aic.sigma_mu_inv": MSD_SIGMA_MU_INV}),
        "msd_kappa": (msd, {"aic.kappa_mu": MSD_KAPPA_MU, "aic.kappa_a": MSD_KAPPA_A}),
        "msd_pid_limit": (msd_pid, {"aic.sigma_o_inv": MSD_PID_SIGMA_O_INV, "aic.sigma_o_prime_inv": MSD_PID_SIGMA_O_PRIME_INV}),
        "panda_sigma_mu_tau": (panda, {"aic.sigma_mu_inv": PANDA_SIGMA_MU_INV, "aic.tau_inv": PANDA_TAU_INV}),
    }
    uaic = load_scenario("panda", ["controller=uaic"])
    mrac = load_scenario("panda", ["controller=mrac"])
    maps["panda_uaic_kp_kd"] = (uaic, {"uaic.kp": UAIC_KP, "uaic.kd": UAIC_KD})
    maps["panda_mrac_alpha"] = (mrac, {"mrac.alpha1": MRAC_ALPHA1, "mrac.alpha2": MRAC_ALPHA2})
    for key, value in LEARNING_CASES:
        grid = {"aic.sigma_o_inv": PANDA_SENSORY, "aic.sigma_o_prime_inv": PANDA_SENSORY}
        maps[f"panda_learning_{key.split('.')[-1]}"] = (st.replace_field(panda, key, value), grid)

    # The runs with updates whose learned hyperparameters are drawn over the maps.
    learning = panda_experiments.demo_scenario()  # the tuned Panda with the learning rates `reproduce panda` chose
    learning_runs = simulate_many(
        [st.replace_field(learning, key, value) for key, value in LEARNING_CASES],
        max_workers=workers,
        keep=("t", "sensory_precision", "tau_inverse"),
    )
    checkpoints = []
    for (key, value), run in zip(LEARNING_CASES, learning_runs):
        n, t = run.scenario.num_joints, run.data["t"]
        for tc in np.arange(0.0, t[-1] + 1e-9, CHECKPOINT_S):
            k = int(np.argmin(np.abs(t - tc)))
            p, tau = run.data["sensory_precision"][:, k], run.data["tau_inverse"][:, k]
            s = run.scenario.replace({"aic.sigma_o_inv": p[:n].tolist(), "aic.sigma_o_prime_inv": p[n:].tolist(), "aic.tau_inv": tau.tolist()})
            checkpoints.append(({"case": key, "t": float(t[k])}, s))

    jobs = {name: _jobs(base, grid) for name, (base, grid) in maps.items()}
    flat = [job for name in maps for job in jobs[name]] + checkpoints
    results = st.evaluate_points(flat, workers=workers)
    rows, i = {}, 0
    for name in maps:
        rows[name] = [r for r, _ in results[i : i + len(jobs[name])]]
        i += len(jobs[name])
    along = [r for r, _ in results[i:]]
    # The committed tables leave out the wall time of each point, so that they regenerate identically.
    timeless = lambda table: [{k: v for k, v in r.items() if k != "seconds"} for r in table]  # noqa: E731
    for name in maps:
        st.write_table(timeless(rows[name]), out_dir, f"stability_{name}")
    st.write_table(timeless(along), out_dir, "stability_panda_along_runs")

    # The Tables I–II cases, as experiments/panda.py builds them.
    cases = [(table, label, load_scenario("panda", changes=changes)) for table, label, changes in panda_experiments._cases()]
    table_points = {label: st.linearize_scenario(s) for _, label, s in cases}
    numbers = _numbers(msd, msd_pid, panda, rows, along, table_points, learning_runs)

    # Figures.
    figures = {}
    control = [(t, msd.aic.sigma_mu_inv[0]) for t in msd_experiments.CONTROL_TAU_INV]
    raised = [(1.0, s) for s in msd_experiments.SIGMA_MU_INV]
    figures["msd"] = "msd_maps.png"
    _map_figure(
        [
            (rows["msd_tau_sigma_mu"], "aic.tau_inv", "aic.sigma_mu_inv", f"τ⁻¹ against Σ_μ⁻¹ (κ_μ = {msd.aic.kappa_mu[0]:g}, κ_a = {msd.aic.kappa_a[0]:g})",
             lambda ax: (_points(ax, control, "o", "Fig. 3: τ⁻¹ cases"), _points(ax, raised, "s", "Fig. 4–5: Σ_μ⁻¹ cases"))),
            (rows["msd_kappa"], "aic.kappa_mu", "aic.kappa_a", f"κ_μ against κ_a (τ⁻¹ = {msd.aic.tau_inv[0]:g}, Σ_μ⁻¹ = {msd.aic.sigma_mu_inv[0]:g})",
             lambda ax: _points(ax, [(msd.aic.kappa_mu[0], msd.aic.kappa_a[0])], "o", "the paper's κ_μ, κ_a")),
        ],
        os.path.join(out_dir, figures["msd"]),
        "mass-spring-damper (drake_aic/scenarios/msd.yaml)",
    )
    figures["pid"] = "msd_pid_limit_routh.png"

    def routh(ax):
        m, c, k, ka = msd.robot.msd.mass, msd.robot.msd.damping, msd.robot.msd.stiffness, msd.aic.kappa_a[0]
        po_p = MSD_PID_SIGMA_O_PRIME_INV
        ax.plot(c * (k + ka * po_p) / (m * ka), po_p, "--", color="gold", lw=2, label="Routh: c(k + κ_a Σ_o'⁻¹) = m κ_a Σ_o⁻¹")
        pid_run = msd_experiments.PID_LIMIT_SETTINGS["aic.sigma_o_inv"]
        _points(ax, [(pid_run, msd.aic.sigma_o_prime_inv[0])], "o", f"docs/msd.md's PID-limit run (Σ_o⁻¹ = {pid_run:g})")

    _map_figure(
        [(rows["msd_pid_limit"], "aic.sigma_o_inv", "aic.sigma_o_prime_inv", f"τ⁻¹ = ∞ (the PI limit), κ_a = {msd.aic.kappa_a[0]:g}", routh)],
        os.path.join(out_dir, figures["pid"]),
        "mass-spring-damper in the PID limit",
    )
    figures["panda"] = "panda_sigma_mu_tau.png"
    marks = {"I": [], "II": []}
    for table, _, s in cases:
        marks[table].append((s.aic.sigma_mu_inv[0], s.aic.tau_inv[0]))
    _map_figure(
        [(rows["panda_sigma_mu_tau"], "aic.sigma_mu_inv", "aic.tau_inv", "Panda, tuned point; ρ: worst of the three pick-and-place goals",
          lambda ax: (_points(ax, marks["I"], "o", "Table I: Σ_μ⁻¹ = " + ", ".join(f"{x:g}" for x, _ in marks["I"])),
                      _points(ax, marks["II"], "s", "Table II: τ⁻¹ = " + ", ".join(f"{y:g}" for _, y in marks["II"]))))],
        os.path.join(out_dir, figures["panda"]),
        "Panda (drake_aic/scenarios/panda.yaml)",
    )
    figures["learning"] = "panda_learning.png"
    panels = []
    for (key, value), run in zip(LEARNING_CASES, learning_runs):
        t, po, pop, _ = _learned_path(run)

        def draw(ax, t=t, po=po, pop=pop):
            ax.plot(po, pop, "-", color="k", lw=1.5, label="learned Σ_o⁻¹, Σ_o'⁻¹ (mean over joints)")
            every = [int(np.argmin(np.abs(t - tc))) for tc in np.arange(5.0, t[-1] + 1e-9, 5.0)]
            ax.plot(po[every], pop[every], ".", color="k", ms=7, label="every 5 s")
            _points(ax, [(po[0], pop[0])], "o", "start (t = 0)")
            _points(ax, [(po[-1], pop[-1])], "s", f"end (t = {t[-1]:.0f} s)")

        title = f"Panda, {sm.LABELS[key]} = {value:g}: Σ_o⁻¹ against Σ_o'⁻¹, τ⁻¹ at its start"
        panels.append((rows[f"panda_learning_{key.split('.')[-1]}"], "aic.sigma_o_inv", "aic.sigma_o_prime_inv", title, draw))
    _map_figure(panels, os.path.join(out_dir, figures["learning"]), "where the learned precisions take the two runs that diverge without updates")
    figures["uaic_mrac"] = "panda_uaic_mrac.png"
    u, m = uaic.uaic.resolved(), mrac.mrac.resolved()
    _map_figure(
        [(rows["panda_uaic_kp_kd"], "uaic.kp", "uaic.kd",
          f"u-AIC (preset {u.preset}: κ_μ = {u.kappa_mu[0]:g}, Σ_μ⁻¹ = {u.sigma_mu_inv[0]:g}, K_i = {u.ki[0]:g}): K_p against K_d",
          lambda ax: _points(ax, [(u.kp[0], u.kd[0])], "o", "published K_p, K_d")),
         (rows["panda_mrac_alpha"], "mrac.alpha1", "mrac.alpha2",
          f"MRAC (preset {m.preset}), adaptation frozen: α1 against α2, one value on every joint",
          lambda ax: ax.plot([min(m.alpha1), max(m.alpha1)], [m.alpha2[0]] * 2, "o-", color="k", mfc="none", ms=8,
                             label=f"published α1 ∈ [{min(m.alpha1):g}, {max(m.alpha1):g}], α2 = {m.alpha2[0]:g}"))],
        os.path.join(out_dir, figures["uaic_mrac"]),
        "the group's later controllers on the Panda",
    )
    figures["along"] = "panda_radius_along_runs.png"
    _plot_along(along, table_points, os.path.join(out_dir, figures["along"]))

    numbers["wall_min"] = (time.perf_counter() - start) / 60
    numbers["linearizations"] = sum(len(j) for j in jobs.values()) + len(checkpoints)
    numbers["workers"] = workers
    rel = os.path.relpath(out_dir, os.path.dirname(os.path.abspath(markdown_path)) or ".")
    numbers.update({f"fig_{k}": f"{rel}/{v}" for k, v in figures.items()})
    numbers["out"] = out_dir
    numbers["rel"] = rel
    with open(os.path.join(out_dir, "stability_numbers.json"), "w") as f:
        json.dump(json_safe(numbers), f, indent=2)
        f.write("\n")
    write_report(numbers, markdown_path)


def write_report(numbers: dict, markdown_path: str) -> None:
    """templates/stability.md with its named numbers filled in."""
    template = (resources.files("drake_aic") / "experiments" / "templates" / "stability.md").read_text()
    with open(markdown_path, "w") as f:
        f.write(template.format(**numbers))


def _plot_along(along, table_points, path):
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for key, value in LEARNING_CASES:
        rows = [r for r in along if r["case"] == key]
        label = f"{sm.LABELS[key]} = {value:g}"
        line = ax.plot([r["t"] for r in rows], [r["spectral_radius"] for r in rows], "o-", ms=3, label=f"{label}, with updates")
        without = next(v for k, v in table_points.items() if k.replace(" I", "") == label)[1].spectral_radius
        ax.axhline(without, ls=":", color=line[0].get_color(), label=f"{label}, without updates")
    ax.axhline(1.0, color="k", lw=1)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("ρ, learner frozen at its values at t")
    ax.set_title("Panda pick-and-place with updates: the loop's spectral radius along the run (worst goal)", fontsize=9)
    ax.legend(fontsize=7, loc="center right")
    save(fig, path)


def _rate(r):
    """Growth (> 0) or decay (< 0) rate of the slowest mode, 1/s."""
    return r["slowest_rate"]


def _numbers(msd, msd_pid, panda, rows, along, table_points, learning_runs) -> dict:
    """Every number the template names."""
    out = {}
    # msd, the paper's point and the raised Σ_μ⁻¹ cases
    from drake_aic.experiments import msd as msd_experiments
    from drake_aic.plants.torque_limiter import PANDA_TORQUE_RATE_LIMIT

    r = st.evaluate({}, msd)[0]
    out.update(msd_rho=r["spectral_radius"], msd_rate=_rate(r), msd_freq=r["slowest_frequency_hz"])
    out.update(msd_states=r["num_states"], msd_moving=r["num_moving_states"], rate_limit=PANDA_TORQUE_RATE_LIMIT)
    names = ("aic.tau_inv", "aic.sigma_mu_inv", "aic.kappa_mu", "aic.kappa_a", "aic.sigma_o_inv", "aic.sigma_o_prime_inv")
    out["msd_point"] = ", ".join(f"{sm.LABELS[k].split(' (')[0]} = {msd.field(k)[0]:g}" for k in names)
    out["msd_sigma_o"], out["msd_action_limit"] = msd.aic.sigma_o_inv[0], msd.aic.action_limit[0]
    out["pid_run_sigma_o"] = msd_experiments.PID_LIMIT_SETTINGS["aic.sigma_o_inv"]
    out["panda_point"] = ", ".join(f"{sm.LABELS[k]} = {panda.field(k)[0]:g}" for k in ("aic.sigma_mu_inv", "aic.tau_inv"))
    out["msd_boundary_sigma_mu"] = st.boundary(msd, "aic.sigma_mu_inv", 0.1, 5.0)
    out["msd_boundary_tau"] = st.boundary(msd, "aic.tau_inv", 1.0, 10.0)
    for s_mu in (0.5, 1.0):
        r = st.evaluate({}, st.replace_field(msd, "aic.sigma_mu_inv", s_mu))[0]
        key = f"{s_mu:g}".replace(".", "")
        out[f"msd_rho_smu{key}"], out[f"msd_rate_smu{key}"] = r["spectral_radius"], _rate(r)
    for t_inv in (2.0, 3.0, 5.0):
        r = st.evaluate({}, st.replace_field(msd, "aic.tau_inv", t_inv))[0]
        out[f"msd_rate_tau{t_inv:g}"] = _rate(r)
    kap = rows["msd_kappa"]
    out["msd_kappa_stable_share"] = np.mean([r["stable"] for r in kap]) * 100
    # the PID limit against Routh: bisected boundaries
    m, c, k, ka = msd.robot.msd.mass, msd.robot.msd.damping, msd.robot.msd.stiffness, msd.aic.kappa_a[0]
    errors = []
    for po_p in (0.1, 0.6, 1.5):
        routh = c * (k + ka * po_p) / (m * ka)
        found = st.boundary(st.replace_field(msd_pid, "aic.sigma_o_prime_inv", po_p), "aic.sigma_o_inv", 0.5 * routh, 1.5 * routh, tol=1e-9)
        errors.append(abs(found / routh - 1))
    out["routh_max_rel_error"] = max(errors)
    r = st.evaluate({}, msd_pid)[0]
    out["pid_rho"] = r["spectral_radius"]
    # the Panda
    times, _ = target_schedule(panda)
    segment = float(np.min(np.diff(times)))
    out["segment"] = segment
    out["panda_pid_rho"] = st.linearize_scenario(st.replace_field(panda, "aic.tau_inv", float("inf")))[1].spectral_radius
    tuned = st.linearize_scenario(panda)[1]
    out.update(panda_rho=tuned.spectral_radius, panda_rate=tuned.slowest_mode().rate)
    out.update(panda_states=len(tuned.x_eq), panda_moving=int(tuned.moving.sum()))
    slow = tuned.slowest_mode()
    out["panda_slow_freq"], out["panda_slow_joint"] = slow.frequency, slow.dominant_joint
    weak = tuned.least_damped_mode()
    out["panda_weak_zeta"], out["panda_weak_freq"], out["panda_weak_joint"] = weak.damping_ratio, weak.frequency, weak.dominant_joint
    for label, (goal, L, radii) in table_points.items():
        key = label.replace("Σ_μ⁻¹ = ", "smu").replace("τ⁻¹ = ", "tau").replace(" I", "").replace(".", "")
        m_slow = L.slowest_mode()
        out[f"t_{key}_rho"] = L.spectral_radius
        out[f"t_{key}_rate"] = m_slow.rate
        out[f"t_{key}_freq"] = m_slow.frequency
        share = m_slow.joint_participation
        top = np.argsort(-share)[:2]
        out[f"t_{key}_joints"] = f"{top[0] + 1} ({share[top[0]]:.0%}) and {top[1] + 1} ({share[top[1]]:.0%})"
        out[f"t_{key}_efold"] = 1 / m_slow.rate if m_slow.rate > 0 else float("inf")
        out[f"t_{key}_goal"] = goal
        out[f"t_{key}_segment_growth"] = float(np.exp(m_slow.rate * segment))
    out["panda_boundary_sigma_mu"] = st.boundary(panda, "aic.sigma_mu_inv", 0.1, 0.5)
    out["panda_boundary_tau"] = st.boundary(panda, "aic.tau_inv", 1.0, 3.0)
    # the runs with updates
    for (key, value), run in zip(LEARNING_CASES, learning_runs):
        rows_k = [r for r in along if r["case"] == key]
        crossing = next((r["t"] for r in rows_k if r["stable"]), float("nan"))
        t, po, pop, tau = _learned_path(run)
        name = "smu05" if key == "aic.sigma_mu_inv" else "tau3"
        out[f"run_{name}_cross"] = crossing
        out[f"run_{name}_po_end"], out[f"run_{name}_pop_end"], out[f"run_{name}_tau_end"] = po[-1], pop[-1], tau[-1]
        out[f"run_{name}_rho_end"] = rows_k[-1]["spectral_radius"]
        final = run.data["sensory_precision"][:, -1]
        out[f"run_{name}_joint_spread"] = 100 * float(np.max(np.ptp(final.reshape(2, -1), axis=1) / final.reshape(2, -1).mean(axis=1)))
        out[f"run_{name}_rate_end"] = rows_k[-1]["slowest_rate"]
        k_cross = int(np.argmin(np.abs(t - crossing))) if np.isfinite(crossing) else -1
        out[f"run_{name}_po_cross"], out[f"run_{name}_pop_cross"] = po[k_cross], pop[k_cross]
    out["kappa_sigma"], out["kappa_tau"] = learning_runs[0].scenario.learning.kappa_sigma[0], learning_runs[0].scenario.learning.kappa_tau[0]
    out.update(_uaic_mrac_numbers(rows))
    return out


def _uaic_mrac_numbers(rows) -> dict:
    """The u-AIC's and the frozen MRAC's numbers: ρ at the published points, their slowest
    modes, the stable share of each map."""
    out = {}
    for name, overrides in (("uaic", ["controller=uaic"]), ("uaic_tuning", ["controller=uaic", "uaic.preset=uaic_tuning"]),
                            ("mrac", ["controller=mrac"])):
        worst, lin, radii = st.linearize_scenario(load_scenario("panda", overrides))
        slow = lin.slowest_mode()
        out.update({f"{name}_rho": lin.spectral_radius, f"{name}_goal": worst, f"{name}_rate": slow.rate,
                    f"{name}_freq": slow.frequency, f"{name}_joint": slow.dominant_joint,
                    f"{name}_moving": int(lin.moving.sum()), f"{name}_states": len(lin.x_eq)})
        out.update({f"{name}_rho_{goal}": radius for goal, radius in radii.items()})
    for name in ("panda_uaic_kp_kd", "panda_mrac_alpha"):
        out[f"{name}_stable_share"] = 100 * float(np.mean([r["stable"] for r in rows[name]]))
    return out
