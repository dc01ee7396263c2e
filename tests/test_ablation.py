"""The factor ablation (issue 27): a factor group swapped into the baseline changes the
claims' verdicts exactly as judging that evidence directly does, the change in return is
``ilpo.stats.compare``'s, and REPRODUCTION.md shows the rows."""

from __future__ import annotations

from test_claims import MC, verdict

from ilpo.paper.ablation import Ablation, FactorRun, render_ablation
from ilpo.paper.factors import ablation
from ilpo.paper.report import Reproduction, render_markdown
from ilpo.stats import compare
from ilpo.sweeps.aggregation import SweepSummary
from ilpo.sweeps.config import SweepConfig
from ilpo.testing import summary_of

BASE = {
    "ilpo-deterministic": [-200.0] * 10 + [-180.0, -190.0],
    "ilpo-mp-deterministic": [-185.0, -200.0, -175.0, -200.0],
}
COLLAPSED = {"ilpo-deterministic": 9}
FACTOR = SweepConfig(env="MountainCar-v0", methods=["ilpo-mp"], experts=["deterministic"], seeds=6)
BETTER = [-150.0, -140.0, -160.0, -145.0, -155.0, -150.0]
# a setup that changes two groups: its ILPO collapses (as the paper's), its ILPO-MP is better
BOTH = SweepConfig(
    env="MountainCar-v0", methods=["ilpo", "ilpo-mp"], experts=["deterministic"], seeds=6
)
ILPO = [-200.0] * 5 + [-195.0]


def c2_ablation(
    baseline: SweepSummary, *factors: FactorRun, favoured: str | None = None
) -> Ablation:
    return ablation(
        "MountainCar-v0", baseline, "the baseline", "screening", ["C2"], factors, favoured
    )


def test_a_factor_group_in_place_of_the_baselines_changes_the_verdict() -> None:
    baseline = summary_of(MC, BASE, COLLAPSED)
    factor = summary_of(FACTOR, {"ilpo-mp-deterministic": BETTER})
    two = summary_of(FACTOR, {"ilpo-mp-deterministic": BETTER[:2]})
    pending = two.model_copy(  # 2 of its 6 seeds done
        update={"groups": [g.model_copy(update={"seeds": 6}) for g in two.groups]}
    )
    result = c2_ablation(
        baseline,
        FactorRun(name="std-prior", setting="--prior-features standardized", sweep=factor),
        FactorRun(name="half", setting="--observation expert", sweep=pending),
        FactorRun(name="later", setting="--remap.protocol original"),
    )
    # the baseline's verdict is judge's on the baseline; the row's, judge's on the swap
    assert result.baseline_verdicts == {"C2": verdict("C2", {"MountainCar-v0": baseline}).verdict}
    assert result.baseline_verdicts["C2"] == "partly"
    swapped = summary_of(MC, {**BASE, "ilpo-mp-deterministic": BETTER}, COLLAPSED)
    row, unfinished = result.rows
    assert row.verdicts == {"C2": verdict("C2", {"MountainCar-v0": swapped}).verdict}
    assert row.verdicts["C2"] == "reproduced"
    assert unfinished.finished == 2 and unfinished.verdicts == {}  # not judged before it ends
    # the change is the difference of seed-level means with compare's interval and Welch p
    want = compare("a", BETTER, "b", BASE["ilpo-mp-deterministic"])
    assert want is not None and want.welch is not None
    assert row.change == want.difference and row.welch_p == want.welch.p
    assert row.final_return == sum(BETTER) / 6 and row.baseline_return == -190.0
    # Markdown: one row per group, the unrun factor named, the verdict change shown
    lines = render_ablation(result)
    assert any("`--remap.protocol original` | not run yet" in line for line in lines)
    (line,) = [x for x in lines if x.startswith("| `--prior-features standardized`")]
    assert "| 6/6 |" in line and "partly → **reproduced**" in line
    assert f"{want.difference.value:+.1f}" in line
    rep = Reproduction(command="test", protocols={}, claims=[], ablation=result)
    assert "## Factor ablation" in render_markdown(rep)
    assert "## Factor ablation" not in render_markdown(rep.model_copy(update={"ablation": None}))


def test_a_setup_of_several_groups_is_judged_with_all_of_them_in_place() -> None:
    # issue 27: the favoured setup changes every group, so C2 must see its ILPO and its
    # ILPO-MP together (one group at a time, a better ILPO alone makes C2 "not reproduced")
    baseline = summary_of(MC, BASE, COLLAPSED)
    setup = summary_of(BOTH, {"ilpo-deterministic": ILPO, "ilpo-mp-deterministic": BETTER},
                       {"ilpo-deterministic": 6})  # fmt: skip
    half = summary_of(BOTH, {"ilpo-deterministic": ILPO})  # its ILPO-MP group not run yet
    result = c2_ablation(
        baseline,
        FactorRun(name="setup", setting="--observation expert", sweep=setup, protocol="12 x 25"),
        FactorRun(name="half", setting="--observation expert", sweep=half),
        FactorRun(name="one", setting="--prior-features standardized",
                  sweep=summary_of(FACTOR, {"ilpo-mp-deterministic": BETTER})),
    )  # fmt: skip
    whole = summary_of(MC, {**BASE, "ilpo-deterministic": ILPO, "ilpo-mp-deterministic": BETTER},
                       {"ilpo-deterministic": 6})  # fmt: skip
    by_name = {f.name: f for f in result.factors}
    assert by_name["setup"].verdicts == {"C2": verdict("C2", {"MountainCar-v0": whole}).verdict}
    assert by_name["setup"].verdicts["C2"] == "reproduced"
    # the same groups judged one at a time give other verdicts than the setup as a whole
    alone = [r.verdicts["C2"] for r in result.rows if r.factor == "setup"]
    assert alone == ["partly", "reproduced"]
    assert by_name["half"].verdicts == {}  # judged whole only once every group finished
    assert by_name["one"].verdicts == {}  # one group: its row is the whole
    lines = render_ablation(result)
    (line,) = [x for x in lines if "| all 2 groups |" in x]
    assert line.startswith("| `--observation expert` (12 x 25) |")
    assert line.endswith("| partly → **reproduced** |")
    header = next(x for x in lines if x.startswith("| factor |"))
    assert line.count("|") == header.count("|")  # a full row


def test_each_claim_as_most_likely_run_is_the_favoured_setups_verdict() -> None:
    # issue 27: REPRODUCTION.md and the Paper page show each claim as written and as most
    # likely run (the favoured setup at the paper protocol), and how far that run got
    baseline = summary_of(MC, BASE, COLLAPSED)
    setup = summary_of(BOTH, {"ilpo-deterministic": ILPO, "ilpo-mp-deterministic": BETTER},
                       {"ilpo-deterministic": 6})  # fmt: skip
    half = summary_of(BOTH, {"ilpo-deterministic": ILPO})
    half = half.model_copy(  # its ILPO-MP group planned, not started
        update={"groups": [g.model_copy(update={"seeds": 6}) for g in half.groups]}
    )
    run = FactorRun(name="setup", setting="--observation expert", protocol="12 x 25")
    done = c2_ablation(baseline, run.model_copy(update={"sweep": setup}), favoured="setup")
    assert done.as_likely_run == {"C2": "reproduced"} == done.factors[0].verdicts
    going = c2_ablation(baseline, run.model_copy(update={"sweep": half}), favoured="setup")
    assert going.as_likely_run == {"C2": "running (1 of 2 groups)"}
    assert c2_ablation(baseline, run, favoured="setup").as_likely_run == {"C2": "not run yet"}
    assert c2_ablation(baseline, run.model_copy(update={"sweep": setup})).as_likely_run == {}
    # REPRODUCTION.md: a column beside the verdict as written, "–" for a claim not touched
    claims = [verdict(i, {"MountainCar-v0": baseline}) for i in ("C1", "C2")]
    text = render_markdown(Reproduction(command="t", protocols={}, claims=claims, ablation=going))
    header = next(x for x in text.splitlines() if x.startswith("| claim |"))
    assert header.startswith("| claim | paper | where | verdict | as most likely run |")
    (c1,) = [x for x in text.splitlines() if x.startswith("| C1 |")]
    (c2,) = [x for x in text.splitlines() if x.startswith("| C2 |")]
    assert "| **partly** | running (1 of 2 groups) |" in c2
    assert c1.split(" | ")[4] == "–" and c1.count("|") == header.count("|")
    plain = render_markdown(Reproduction(command="t", protocols={}, claims=claims))
    assert "as most likely run" not in plain  # no ablation: the column is not there


def test_the_claims_as_most_likely_run_say_what_their_checks_read() -> None:
    # issue 27: "if no combination reproduces a claim, say so and why": each claim of the
    # favoured setup with the reason its check gives on that setup's groups
    baseline = summary_of(MC, BASE, COLLAPSED)
    # a setup whose ILPO no longer collapses and whose ILPO-MP is no better
    fine = summary_of(BOTH, {"ilpo-deterministic": BETTER, "ilpo-mp-deterministic": ILPO})
    run = FactorRun(name="setup", setting="--observation expert", sweep=fine, protocol="12 x 25")
    result = c2_ablation(baseline, run, favoured="setup")
    whole = summary_of(MC, {**BASE, "ilpo-deterministic": BETTER, "ilpo-mp-deterministic": ILPO})
    want = verdict("C2", {"MountainCar-v0": whole})
    (f,) = result.factors
    assert f.verdicts == {"C2": want.verdict} and f.reasons == {"C2": want.reason}
    assert want.verdict == "not reproduced" and want.reason
    lines = render_ablation(result)
    at = lines.index("### The claims as most likely run: `--observation expert` (12 x 25)")
    (c2,) = [x for x in lines[at:] if x.startswith("- **C2")]
    # the baseline says "partly": no setup measured here reproduces C2
    # and its ILPO group alone makes the difference (its ILPO-MP alone leaves "partly")
    moved = "`--observation expert` (12 x 25) ilpo-deterministic (→ not reproduced)"
    assert c2 == (
        "- **C2: not reproduced.** No setup measured here reproduces it. Alone, these groups "
        f"change it from partly: {moved}. " + want.reason
    )
    # a setup where some row reproduces it does not say "no setup"
    better = summary_of(FACTOR, {"ilpo-mp-deterministic": BETTER})
    two = c2_ablation(baseline, run, FactorRun(name="b", setting="x", sweep=better),
                      favoured="setup")  # fmt: skip
    (c2,) = [x for x in render_ablation(two) if x.startswith("- **C2")]
    assert c2.startswith("- **C2: not reproduced.** Alone, these groups change it from partly: ")
    assert c2.endswith("; `x` ilpo-mp-deterministic (→ reproduced). " + want.reason)
    # before the setup finished there is no such section
    unfinished = c2_ablation(baseline, FactorRun(name="setup", setting="s"), favoured="setup")
    assert not any(x.startswith("### The claims as most likely run") for x in
                   render_ablation(unfinished))  # fmt: skip


def test_the_claims_outside_the_ablation_as_most_likely_run() -> None:
    from test_claims import row

    from ilpo.paper.claims import CLAIMS, Evidence, judge
    from ilpo.paper.factors import likely_claims
    from ilpo.paper.variants import as_likely_rows, changed_envs

    # issue 27: the favoured setup changes MountainCar and Acrobot only (their experts saw
    # VecNormalize's observations); every claim gets a column "as most likely run"
    assert changed_envs(["CartPole-v1", "MountainCar-v0", "Acrobot-v1", "LunarLander-v3"]) == [
        "MountainCar-v0",
        "Acrobot-v1",
    ]
    baseline = summary_of(MC, BASE, COLLAPSED)
    fine = summary_of(BOTH, {"ilpo-deterministic": BETTER, "ilpo-mp-deterministic": ILPO})
    run = FactorRun(name="setup", setting="--observation expert", sweep=fine, protocol="12 x 25")
    a = c2_ablation(baseline, run, favoured="setup")
    assert a.as_likely_reasons == {"C2": a.factors[0].reasons["C2"]}
    # Given Table 2 rows as written (MountainCar k = 3) and in the expert's space (k = 5)
    tables = [
        row("MountainCar-v0", "paper", 0.93, 0.47, 3),
        row("MountainCar-v0", "samples-50k", 0.93, 0.47, 3, samples=50000, subset="all"),
        row("MountainCar-v0", "expert", 0.70, 0.65, 6, observation="expert"),
        row(
            "MountainCar-v0",
            "expert-50k",
            0.70,
            0.65,
            5,
            observation="expert",
            samples=50000,
            subset="all",
        ),
        row("MountainCar-v0", "noisy-50k", 0.99, 0.7, 3, expert="noisy"),
        row("CartPole-v1", "paper", 0.63, 0.0, 2),
    ]
    likely = as_likely_rows(tables, ["MountainCar-v0", "Acrobot-v1"])
    by_variant = {(r.env, r.variant): r for r in likely}
    # the favoured rows stand in the paper setting's place, other environments as they are
    assert by_variant[("MountainCar-v0", "samples-50k")].chosen_k == 5
    assert by_variant[("MountainCar-v0", "paper")].observation == "expert"
    assert by_variant[("CartPole-v1", "paper")] == tables[-1]
    # and a favoured row not measured leaves its place empty, never the row as written
    assert ("MountainCar-v0", "noisy-50k") not in by_variant
    assert ("MountainCar-v0", "expert-50k") not in by_variant
    written = [judge(c, Evidence({}, tables)) for c in CLAIMS]
    done = likely_claims(a, written, tables)
    v, why = done.as_likely_run, done.as_likely_reasons
    assert list(v) == [c.id for c in CLAIMS]  # every claim, in the claims' order
    assert v["C2"] == a.as_likely_run["C2"]  # the ablation's own claims are kept
    # a claim on sweeps of environments the setup does not change is as written
    c1 = next(r for r in written if r.id == "C1")
    assert v["C1"] == c1.verdict and why["C1"].startswith("as written: the setup changes nothing")
    # one on sweeps of a changed environment that was not run is "not run"
    assert v["C7"] == "not run" and "Acrobot-v1" in why["C7"]
    assert v["C10"] == "not run" and "ilpo/MountainCarStochastic-v0" in why["C10"]
    # and an analysis claim is judged on the favoured rows
    c9 = judge(next(c for c in CLAIMS if c.id == "C9"), Evidence({}, likely))
    assert v["C9"] == c9.verdict and why["C9"].endswith(c9.reason)
    assert "held: MountainCar-v0 deterministic: k = 5 (paper 5" in c9.reason
    c9_written = next(r for r in written if r.id == "C9")
    assert "MountainCar-v0 deterministic: k = 3 (paper 5" in c9_written.reason
    # a markdown line per claim in the section
    lines = render_ablation(done)
    assert sum(x.startswith("- **C") for x in lines) == len(CLAIMS)


def test_claims_of_other_changed_environments_read_their_likely_sweeps() -> None:
    from ilpo.paper.claims import CLAIMS, Evidence, judge
    from ilpo.paper.factors import likely_claims, likely_sweep

    # the likely sweep is the paper protocol's, in the expert's observation space
    config = likely_sweep("ilpo/MountainCarStochastic-v0")
    assert config.run["observation"] == "expert" and (config.seeds, config.remaps) == (12, 25)
    assert config.methods == ["ilpo"] and [e.kind for e in config.experts] == ["deterministic"]
    baseline = summary_of(MC, BASE, COLLAPSED)
    fine = summary_of(BOTH, {"ilpo-deterministic": BETTER, "ilpo-mp-deterministic": ILPO})
    run = FactorRun(name="setup", setting="--observation expert", sweep=fine, protocol="12 x 25")
    a = c2_ablation(baseline, run, favoured="setup")
    written = [judge(c, Evidence({})) for c in CLAIMS]
    # Given C10's likely sweep finished: ILPO at random and collapsed in 10 of 12 seeds
    stochastic = summary_of(
        config, {"ilpo-deterministic": [-200.0] * 10 + [-190.0, -195.0]}, {"ilpo-deterministic": 10}
    )
    done = likely_claims(a, written, [], {"ilpo/MountainCarStochastic-v0": stochastic})
    # Then C10 as most likely run is judge's verdict on it, and says where it comes from
    c10 = judge(next(c for c in CLAIMS if c.id == "C10"), Evidence({config.env: stochastic}))
    assert done.as_likely_run["C10"] == c10.verdict == "reproduced"
    why = done.as_likely_reasons["C10"]
    assert why.startswith("ilpo/MountainCarStochastic-v0 in the expert's observation space")
    assert why.endswith(c10.reason)
    # C7, whose sweep is missing, stays "not run" and names the command that runs it
    assert done.as_likely_run["C7"] == "not run"
    assert "fidelity.py --likely C7" in done.as_likely_reasons["C7"]
    # a likely sweep still running is not judged: it says how far it got
    part = summary_of(config, {"ilpo-deterministic": [-200.0] * 5})
    running = part.model_copy(
        update={"groups": [g.model_copy(update={"seeds": 12}) for g in part.groups]}
    )
    later = likely_claims(a, written, [], {"ilpo/MountainCarStochastic-v0": running})
    assert later.as_likely_run["C10"] == "not run"
    assert "5 of 12 members finished" in later.as_likely_reasons["C10"]
