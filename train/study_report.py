"""The study's report: `study.md`, `study.png` and, for a study of scenarios, `scenarios.png`."""

from __future__ import annotations

import math
import pathlib
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from quadsim_jax import files
from quadsim_jax.evaluation import figures, statistics
from quadsim_jax.evaluation.metrics import METRICS, UNITS

# The paper's Table 3 (its agents trained 2 M steps with SB3 defaults; one run each).
PAPER_TABLE3 = {
    "PID": (2.804, 0.420, 3.280, 11.97, 1.300, 0.003, -1.566),
    "DDPG": (4.310, 0.400, 0.640, 0.0, 5.0, 0.328, -14.13),
    "PPO": (4.230, 0.220, 0.960, 0.301, 0.480, 0.052, -1.340),
    "SAC": (4.531, 0.160, 1.160, 61.62, 0.600, 0.256, -1.922),
    "TD3": (3.990, 0.240, 1.220, 6.872, 0.560, 0.054, -2.761),
    "A2C": (4.176, 0.400, 1.980, 18.20, 0.840, 0.236, -3.178),
}


def _cell(entry: dict[str, Any]) -> str:
    mean, (low, high) = entry["mean"], entry["ci95"]
    if not math.isfinite(mean):
        return "diverged"
    if not (math.isfinite(low) and math.isfinite(high)):
        return f"{mean:.4g}"
    return f"{mean:.4g} [{low:.4g}, {high:.4g}]"


PAPER_PPO = dict(zip(METRICS, PAPER_TABLE3["PPO"]))
# Table 3's goal: per seed, rise, settling and steady-state error within the paper's PPO row; overshoot on average
# within 5 %, LQR's 4.3 % rounded up (the paper's reward is optimised by LQR, so its PPO row's 0.301 % is no goal).
TABLE3_GOAL = {metric: PAPER_PPO[metric] for metric in ("rise_time", "settling_time", "steady_state_error")}
OVERSHOOT_GOAL = 5.0


def meets_table3_goal(table3: dict[str, Any]) -> tuple[list[bool], float]:
    """Per seed, whether rise, settling and steady-state error are within `TABLE3_GOAL`; the mean overshoot (%)."""
    within = np.ones(len(table3["overshoot"]["values"]), bool)
    for metric, bound in TABLE3_GOAL.items():
        within &= np.asarray(table3[metric]["values"], np.float64) <= bound  # a step that never rose: NaN, not met
    return within.tolist(), float(np.mean(table3["overshoot"]["values"]))


def _table(agents: dict[str, Any], entry: str) -> list[str]:
    names = list(agents)
    lines = [
        "| metric | " + " | ".join(names) + " | " + " | ".join(f"paper {n}" for n in PAPER_TABLE3) + " |",
        "|---|" + "---|" * (len(names) + len(PAPER_TABLE3)),
    ]
    for index, metric in enumerate(METRICS):
        unit = f" ({UNITS[metric]})" if UNITS[metric] else ""
        cells = [_cell(agents[n][entry][metric]) for n in names]
        paper = [f"{row[index]:.4g}" for row in PAPER_TABLE3.values()]
        lines.append(f"| {metric.replace('_', ' ')}{unit} | " + " | ".join(cells + paper) + " |")
    return lines


def _goal_cell(kind: str, goal: tuple[list[bool], float], first_seed: int) -> str:
    """Table 3's goal for a learned agent (`k / n seeds ..., overshoot x %: met`), or `met` / `not met`."""
    within, overshoot = goal
    met = all(within) and overshoot <= OVERSHOOT_GOAL
    if kind != "learned":
        return "met" if met else "not met"
    missed = [str(first_seed + i) for i, ok in enumerate(within) if not ok]
    seeds = f"{sum(within)} / {len(within)} seeds" + (f" (not seed {', '.join(missed)})" if missed else "")
    return f"{seeds}, overshoot {overshoot:.2g} %: {'met' if met else 'not met'}"


def write_markdown(study: dict[str, Any], path: pathlib.Path) -> None:
    """`study.md`: Table 3 with intervals beside the paper's rows, as the paper measures it and on three axes."""
    agents = study["agents"]
    settings = study["settings"]
    names = list(agents)
    first = next(iter(agents.values()))
    goals = [meets_table3_goal(agents[n]["table3"]) for n in names]
    lines = [
        "# Study: learned agents against classical controllers",
        "",
        f"{settings['seeds']} independent trainings per learned agent (seeds {settings['seed']}..."
        f"{settings['seed'] + settings['seeds'] - 1}); classical controllers are deterministic designs evaluated "
        "once on the paper's test.",
        "Each seed's policy: "
        + ", ".join(f"{n} {a['policy']}" for n, a in agents.items() if a["kind"] == "learned")
        + " (best: the checkpoint the trainer's held-out validation battery scored highest, never the paper's "
        "test; final: the last).",
        "Cells: mean [95 % Student-t CI] over seeds (learned) on the paper's step test (see metrics.md of any "
        "run folder for the definitions). The paper's columns are its single runs.",
        "",
        f"## Table 3 as the paper measures it: the {first['table3_variant']} variant, metrics on phi",
        "",
        *_table(agents, "table3"),
        "",
        "| the goal: rise, settling, steady-state error within the paper's PPO row on every seed, "
        f"overshoot <= {OVERSHOOT_GOAL:g} % on average (LQR's 4.3 %) | "
        + " | ".join(_goal_cell(agents[n]["kind"], g, settings["seed"]) for n, g in zip(names, goals))
        + " |",
        "",
        f"## All three axes: the {first['variant']} variant, metrics on phi, theta and psi averaged",
        "",
        *_table(agents, "paper_test"),
    ]
    iqms = [a["paper_test"]["total_reward"] for a in agents.values()]
    iqm_cells = [f"{r['iqm']:.4g} {_interval(r['iqm_ci95'])}" for r in iqms]
    lines += ["", "| total reward, interquartile mean [bootstrap 95 % CI] | " + " | ".join(iqm_cells) + " |"]
    episodes = first["robust"]["episodes"]
    lines += [
        "",
        f"## Robust battery: {episodes} episodes (all four variants), the same for every agent",
        "",
        "Random references, random initial attitudes, noise where the variant has it. Total reward: mean [95 % t CI]"
        " over seeds of each seed's battery mean (learned) or over episodes (classical). P(beats LQR): the share of "
        "paired episodes with a higher total reward than LQR's (ties, within 1e-5 of LQR's magnitude: float "
        "rounding, count half), with a bootstrap CI over the pairs.",
        "",
        "| agent | kind | total reward | P(beats LQR) | training (s) |",
        "|---|---|---|---|---|",
    ]
    for name, agent in agents.items():
        robust = agent["robust"]
        seconds = "" if agent["train_seconds"] is None else f"{agent['train_seconds']:.0f}"
        lines.append(
            f"| {name} | {agent['kind']} | {_cell(robust['total_reward'])} | {robust['p_beats_lqr']:.3f} "
            f"{_interval(robust['p_beats_lqr_ci95'])} | {seconds} |"
        )
    if "scenarios" in study:
        lines += _scenario_sections(study["scenarios"])
    files.write_text(path, "\n".join(lines) + "\n")


WIN_PROBABILITY = 0.9  # with a paired difference whose CI excludes 0: a learned agent beats a controller


def learned_wins(versus: dict[str, Any]) -> bool:
    """Whether a learned agent beats a classical one: P(beats) >= 0.9 and the difference's CI above 0."""
    return versus["p_beats"] >= WIN_PROBABILITY and versus["difference"]["ci95"][0] > 0


def _agent_names(scenarios: dict[str, Any]) -> list[str]:
    """Every agent of any scenario, in first-seen order."""
    return list(dict.fromkeys(n for s in scenarios.values() for n in s["agents"]))


def _scenario_sections(scenarios: dict[str, Any]) -> list[str]:
    """The summary table (scenarios by agents) and one table per scenario."""
    names = _agent_names(scenarios)
    lines = [
        "",
        "## Scenarios: where LQR's assumptions break",
        "",
        "Every agent trains (learned) on the scenario's env; every classical controller is designed once on the "
        "nominal model (it knows the scenario's noise, not its model error, lag, delay or saturation), except that "
        "the controllers listed as structured have the scenario's lag, delay and saturation in their model. Cells: "
        "the robust battery's total reward (mean over seeds, or episodes for a classical controller) and the paired "
        "probability of beating LQR.",
        "",
        "| scenario | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for scenario in scenarios.values():
        cells = []
        for name in names:
            robust = scenario["agents"].get(name, {}).get("robust")
            cells.append("" if robust is None else f"{robust['total_reward']['mean']:.4g}; {robust['p_beats_lqr']:.2f}")
        lines.append(f"| {scenario['title']} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Against the best classical controller of each scenario (the highest robust reward), the best learned agent: "
        f"it wins where P(beats) >= {WIN_PROBABILITY} and the CI of the paired difference excludes 0.",
        "",
        "| scenario | best classical | best learned | P(beats it) | difference | learned wins |",
        "|---|---|---|---|---|---|",
    ]
    for scenario in scenarios.values():
        learned = {n: a for n, a in scenario["agents"].items() if "versus_best_classical" in a["robust"]}
        if not learned:
            continue
        name = max(learned, key=lambda n: learned[n]["robust"]["total_reward"]["mean"])
        versus = learned[name]["robust"]["versus_best_classical"]
        best = scenario["agents"][versus["agent"]]["robust"]["total_reward"]["mean"]
        lines.append(
            f"| {scenario['title']} | {versus['agent']} ({best:.4g}) | {name} "
            f"({learned[name]['robust']['total_reward']['mean']:.4g}) | {versus['p_beats']:.3f} "
            f"{_interval(versus['p_beats_ci95'])} | {_cell(versus['difference'])} | "
            f"{'yes' if learned_wins(versus) else 'no'} |"
        )
    for key, scenario in scenarios.items():
        structured = ", ".join(scenario["structured_controllers"]) or "none"
        first = next(iter(scenario["agents"].values()))
        lines += [
            "",
            f"### {scenario['title']} (`{key}`): {scenario['description']}",
            "",
            f"Settings: `{scenario['settings']}`; structured controllers: {structured}; robust battery: "
            f"{first['robust']['episodes']} episodes, the same for every agent. Paper's test: the "
            f"{first['variant']} env. Difference to LQR: the paired difference of total reward, mean [95 % t CI] "
            "over seeds (learned) or episodes (classical).",
            "",
            "| agent | kind | paper's test | robust battery | difference to LQR | P(beats LQR) | training (s) |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, agent in scenario["agents"].items():
            robust = agent["robust"]
            seconds = "" if agent["train_seconds"] is None else f"{agent['train_seconds']:.0f}"
            lines.append(
                f"| {name} | {agent['kind']} | {_cell(agent['paper_test']['total_reward'])} | "
                f"{_cell(robust['total_reward'])} | {_cell(robust['difference_to_lqr'])} | "
                f"{robust['p_beats_lqr']:.3f} {_interval(robust['p_beats_lqr_ci95'])} | {seconds} |"
            )
    return lines


def _interval(bounds) -> str:
    low, high = bounds
    return f"[{low:.3g}, {high:.3g}]" if math.isfinite(low) and math.isfinite(high) else ""


def write_figure(study: dict[str, Any], runs: dict[str, dict[str, Any]], path: pathlib.Path) -> None:
    """Per-seed paper-test rewards per agent, and phi's step response with a CI band over seeds."""
    fig = Figure(figsize=(12, 4.5), layout="tight")
    left, right = fig.subplots(1, 2)
    for index, agent in enumerate(study["agents"].values()):
        values = np.asarray(agent["paper_test"]["total_reward"]["values"], np.float64)
        left.scatter(np.full(values.size, index), values, s=18, zorder=3)
        mean, (low, high) = agent["paper_test"]["total_reward"]["mean"], agent["paper_test"]["total_reward"]["ci95"]
        if math.isfinite(low):
            left.errorbar(index + 0.15, mean, yerr=[[mean - low], [high - mean]], fmt="k_", capsize=4)
    left.set_xticks(range(len(study["agents"])), list(study["agents"]), rotation=30)
    left.set_ylabel("total reward, paper's test (per seed; mean and 95 % CI)")
    left.grid(alpha=0.3)
    styles = ("-", "--", ":", "-.")
    for index, (name, run) in enumerate(runs.items()):
        x = np.asarray(run["responses"], np.float64)[..., 0]  # (seeds, T + 1) phi
        t = np.asarray(run["time"], np.float64)
        style = styles[index % len(styles)]
        line = right.plot(t, x.mean(axis=0), style, label=name, lw=1.3)[0]
        if x.shape[0] > 1:
            bands = np.array([statistics.mean_ci(column)[1:] for column in x.T])
            right.fill_between(t, bands[:, 0], bands[:, 1], color=line.get_color(), alpha=0.2, lw=0)
    right.axhline(1.0, color="k", ls="--", lw=0.8, label="reference")
    right.set_xlabel("time (s)")
    right.set_ylabel("phi (rad), mean over seeds and 95 % CI")
    right.legend(fontsize=7)
    right.grid(alpha=0.3)
    variant = next(iter(study["agents"].values()))["variant"]
    fig.suptitle(f"The paper's step test ({variant}): study of {study['settings']['seeds']} seeds per learned agent")
    figures.save(fig, path)


def write_scenarios_figure(study: dict[str, Any], path: pathlib.Path) -> None:
    """The robust battery's total reward per scenario, one marker and 95 % CI bar per agent."""
    scenarios = study["scenarios"]
    names = _agent_names(scenarios)
    fig = Figure(figsize=(max(8.0, 1.4 * len(scenarios) + 3), 4.5), layout="tight")
    axes = fig.subplots()
    width = 0.8 / max(1, len(names))
    for index, name in enumerate(names):
        x, means, errors = [], [], [[], []]
        for position, scenario in enumerate(scenarios.values()):
            if name not in scenario["agents"]:
                continue
            entry = scenario["agents"][name]["robust"]["total_reward"]
            mean, (low, high) = entry["mean"], entry["ci95"]
            x.append(position - 0.4 + width * (index + 0.5))
            means.append(mean)
            errors[0].append(mean - low if math.isfinite(low) else 0.0)
            errors[1].append(high - mean if math.isfinite(high) else 0.0)
        axes.errorbar(x, means, yerr=errors, fmt="o", ms=4, capsize=3, label=name)
    axes.set_xticks(range(len(scenarios)), [s["title"] for s in scenarios.values()], rotation=20)
    axes.set_ylabel("total reward, robust battery (mean and 95 % CI)")
    axes.grid(alpha=0.3)
    axes.legend(fontsize=7, ncol=2)
    seeds = study["settings"]["seeds"]
    fig.suptitle(f"Scenarios: {seeds} seeds per learned agent, classical designs on the nominal model")
    figures.save(fig, path)
