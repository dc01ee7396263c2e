"""The claims registry (ilpo.paper.claims): sweeps shared by claims, verdicts on constructed sweep
summaries and table rows, and experiments/reproduce.py end to end on a tiny protocol (C10:
its sweep is one group, the cheapest of the claims)."""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Any

import pytest

from experiments import export_sweep, reproduce
from ilpo.cli import build_parser, sweep_config_from_args
from ilpo.paper.claims import (
    CLAIMS,
    PAPER_TABLE1,
    PAPER_TABLE2,
    PROTOCOLS,
    Evidence,
    Protocol,
    Reproduction,
    SweepRef,
    TableVariant,
    choose_result,
    combine,
    env_sweep,
    env_sweeps,
    get_claims,
    judge,
    render_markdown,
    table_reasons,
)
from ilpo.paper.tables import OUR_PONG, PAPER_PONG, PIXEL_PONG, paper_latents
from ilpo.sweeps.runner import (
    Curve,
    SweepSummary,
    UniqueLatents,
    aggregate,
    finished_only,
    read_sweep,
)
from ilpo.testing import TINY_BUDGETS, summary_of

ROOT = Path(__file__).resolve().parents[1]
COMMITTED_MC = ROOT / "experiments" / "results" / "mountaincar-protocol"
"""The committed paper-protocol MountainCar sweep (C2, C3)."""


MC = env_sweep("MountainCar-v0", PROTOCOLS["paper"])


def test_claims_that_read_one_environment_share_its_sweep() -> None:
    assert [c.id for c in CLAIMS] == [f"C{i}" for i in range(1, 11)]
    sweeps = env_sweeps(PROTOCOLS["quick"])
    # C2 and C3 read MountainCar: one sweep with the union of their methods and experts
    assert list(sweeps).count("MountainCar-v0") == 1
    assert sweeps["MountainCar-v0"].methods == ["ilpo", "ilpo-mp", "guided"]
    assert [e.kind for e in sweeps["MountainCar-v0"].experts] == ["deterministic", "noisy"]
    # the same config whichever claims are asked for (the sweep dir and its resume rule)
    assert (
        env_sweeps(PROTOCOLS["quick"], get_claims(["C3"]))["MountainCar-v0"]
        == (sweeps["MountainCar-v0"])
    )
    assert "ilpo/MountainCarStochastic-v0" in sweeps  # C10
    # claims test the paper's setting: ILPO-MP and guided with Table 2's |Z|, ILPO with |A|
    assert sweeps["MountainCar-v0"].latents == {"ilpo-mp": "paper", "guided": "paper"}
    assert sweeps["ilpo/MountainCarStochastic-v0"].latents == {}
    assert PROTOCOLS["paper"].run_of(PAPER_PONG) == {"pretrain": {"epochs": 30}}  # A.1
    # C5 and C6 are the paper's Pong (Wimblepong), not our variant
    assert sweeps[PAPER_PONG].methods == ["ilpo", "ilpo-mp", "guided"]
    assert PIXEL_PONG in sweeps and OUR_PONG not in sweeps
    assert PROTOCOLS["quick"].seeds_of(PIXEL_PONG) == 2
    # Table 2's Pong |Z| for the paper's Pong; our variant's recorded sweeps keep the same
    assert [paper_latents(e, "noisy") for e in (PAPER_PONG, PIXEL_PONG, OUR_PONG)] == [8, 8, 8]
    assert paper_latents(PAPER_PONG, "deterministic") == 6
    with pytest.raises(ValueError, match="unknown claim C11"):
        get_claims(["C11"])


def test_the_committed_mountaincar_protocol_sweep_is_the_paper_protocols() -> None:
    previous = read_sweep(COMMITTED_MC)
    assert previous is not None
    assert previous.config == MC  # so run_sweep resumes it instead of refusing
    assert reproduce.sweep_dir(COMMITTED_MC.parent, "paper", "MountainCar-v0", MC) == COMMITTED_MC
    quick = env_sweep("MountainCar-v0", PROTOCOLS["quick"])
    assert reproduce.sweep_dir(COMMITTED_MC.parent, "quick", "MountainCar-v0", quick).name == (
        "quick-mountaincar-v0"
    )


def test_the_committed_mountaincar_report_is_the_committed_sweeps() -> None:
    # REPORT.md is written from sweep.json by export_sweep; it once said 24 of 72 members
    # finished beside a sweep.json of all 72
    summary = read_sweep(COMMITTED_MC)
    assert summary is not None
    assert (COMMITTED_MC / "REPORT.md").read_text() == export_sweep.report(summary)


def _readme_command(start: str) -> list[str]:
    """The README's shell command that starts with ``start``, continuation lines joined."""
    lines = (ROOT / "README.md").read_text().splitlines()
    first = next(i for i, line in enumerate(lines) if line.startswith(start))
    text = lines[first]
    while text.endswith("\\"):
        first += 1
        text = text[:-1] + " " + lines[first].strip()
    return shlex.split(text)


def test_the_readmes_protocol_command_resumes_the_committed_mountaincar_sweep() -> None:
    # The committed sweep uses Table 2's |Z|; a command without --latents builds another sweep,
    # which `ilpo sweep --out experiments/results/mountaincar-protocol` refuses to resume.
    argv = _readme_command(".venv/bin/ilpo sweep --env MountainCar-v0")[1:]
    committed = read_sweep(COMMITTED_MC)
    assert committed is not None
    assert sweep_config_from_args(build_parser().parse_args(argv)) == committed.config


def verdict(claim_id: str, sweeps: dict[str, SweepSummary], tables: Any = ()) -> Any:
    claim = get_claims([claim_id])[0]
    return judge(claim, Evidence(sweeps, tables), "paper", [])


def test_c2_verdicts_follow_the_groups_and_their_intervals() -> None:
    collapsed_ilpo = [-200.0] * 10 + [-180.0, -190.0]
    mp_far = [-150.0, -140.0, -160.0, -145.0, -155.0, -150.0]
    result = verdict(
        "C2",
        {"MountainCar-v0": summary_of(MC, {"ilpo-deterministic": collapsed_ilpo,
                                            "ilpo-mp-deterministic": mp_far},
                                      {"ilpo-deterministic": 9})},
    )  # fmt: skip
    assert result.verdict == "reproduced", result.reason
    assert [n.group for n in result.numbers] == [g.key for g in MC.groups()]
    ilpo = next(n for n in result.numbers if n.group == "ilpo-deterministic")
    assert ilpo.seeds_collapsed == 9 and ilpo.finished == 12 and ilpo.std is not None

    # ILPO-MP higher, but the difference is not significant: the third check fails -> partly
    mp_close = [-185.0, -200.0, -175.0, -200.0]
    result = verdict(
        "C2",
        {"MountainCar-v0": summary_of(MC, {"ilpo-deterministic": collapsed_ilpo,
                                            "ilpo-mp-deterministic": mp_close},
                                      {"ilpo-deterministic": 9})},
    )  # fmt: skip
    assert result.verdict == "partly"
    assert "higher, but not significantly" in result.reason
    assert "ILPO-MP deterministic above" in result.reason

    # ILPO neither random nor collapsed, ILPO-MP below it: nothing held
    result = verdict(
        "C2",
        {"MountainCar-v0": summary_of(MC, {"ilpo-deterministic": [-120.0, -115.0, -118.0],
                                            "ilpo-mp-deterministic": [-199.0, -200.0, -198.0]})},
    )  # fmt: skip
    assert result.verdict == "not reproduced"

    # ILPO-MP has not run: not run, and the reason keeps what the ILPO groups showed
    result = verdict(
        "C2",
        {"MountainCar-v0": summary_of(MC, {"ilpo-deterministic": collapsed_ilpo},
                                      {"ilpo-deterministic": 9})},
    )  # fmt: skip
    assert result.verdict == "not run"
    assert result.reason.startswith("missing: ilpo-mp vs ilpo")
    assert "so far: held: ILPO deterministic about random" in result.reason
    assert verdict("C2", {}).verdict == "not run"


def test_c3_needs_the_best_group_above_its_own_noisy_expert() -> None:
    # four seeds a group: "best" is now "above every other group" (Welch's test and the
    # bootstrap interval of each difference), which two seeds a group cannot show
    finals = {
        "ilpo-deterministic": [-200.0, -199.0, -200.0, -198.0],
        "ilpo-noisy": [-190.0, -185.0, -188.0, -186.0],
        "ilpo-mp-deterministic": [-170.0, -160.0, -165.0, -168.0],
        "ilpo-mp-noisy": [-120.0, -125.0, -122.0, -118.0],
        "guided-deterministic": [-175.0, -165.0, -170.0, -172.0],
        "guided-noisy": [-150.0, -140.0, -145.0, -148.0],
    }
    sweeps = {"MountainCar-v0": summary_of(MC, finals, expert=-139.0)}
    assert verdict("C3", sweeps).verdict == "reproduced"
    sweeps = {"MountainCar-v0": summary_of(MC, finals, expert=-100.0)}  # a better expert
    result = verdict("C3", sweeps)
    assert result.verdict == "partly" and "above its noisy expert" in result.reason


def test_c1_solved_means_every_seed() -> None:
    cp = env_sweep("CartPole-v1", PROTOCOLS["quick"])
    groups = ["ilpo-deterministic", "ilpo-noisy", "ilpo-mp-deterministic", "ilpo-mp-noisy"]
    good = summary_of(cp, {g: [500.0, 500.0, 490.0] for g in groups}, expert=500.0, random=22.0)
    assert verdict("C1", {"CartPole-v1": good}).verdict == "reproduced"
    one_fails = {g: [500.0, 500.0, 490.0] for g in groups} | {"ilpo-noisy": [500.0, 120.0]}
    result = verdict("C1", {"CartPole-v1": summary_of(cp, one_fails, expert=500.0, random=22.0)})
    assert result.verdict == "partly"
    assert "ILPO noisy solves it every time: 1 of 2" in result.reason


def row(env: str, variant: str, sa: float, ta: float, k: int, **kw: Any) -> TableVariant:
    values: dict[str, Any] = dict(
        env=env, variant=variant, label=variant, data_env=env, expert="deterministic",
        samples=5000, of=50000, subset="random", state_action=sa, transition_action=ta,
        chosen_k=k, min_transitions_vs_clusters=0.3, clusterable=True, seconds=1.0,
    )  # fmt: skip
    values.update(kw)
    return TableVariant(**values)


def test_table_claims_and_their_reasons() -> None:
    rows = [row(env, "paper", sa, ta, 2) for env, (sa, ta) in PAPER_TABLE1.items()]
    rows += [
        row(env, "samples-50k" if x == "deterministic" else "noisy-50k", 0.5, 0.1, k,
            expert=x, samples=50000, subset="all")
        for (env, x), k in PAPER_TABLE2.items()
    ]  # fmt: skip
    assert verdict("C8", {}, rows).verdict == "reproduced"
    assert verdict("C9", {}, rows).verdict == "reproduced"
    # LunarLander's transition-action far from the paper's, closer when standardized
    lunar = [r for r in rows if r.env != "LunarLander-v3" or r.variant != "paper"]
    lunar += [
        row("LunarLander-v3", "paper", 0.85, 0.95, 3),
        row("LunarLander-v3", "standardized", 0.89, 0.45, 6, label="standardized states"),
    ]
    result = verdict("C8", {}, lunar)
    assert result.verdict == "partly"
    assert "LunarLander-v3: 0.85 / 0.95 vs paper 0.9 / 0.42" in result.reason
    reasons = table_reasons(lunar)
    assert "matches within 0.1 with: standardized states" in reasons["LunarLander-v3"]
    assert "leg-contact flags" in reasons["LunarLander-v3"]
    assert verdict("C9", {}, []).verdict == "not run"


def test_combine() -> None:
    from ilpo.paper.claims import Check

    assert combine([])[0] == "not run"
    assert combine([Check(text="a", passed=True)]) == ("reproduced", "a")
    assert combine([Check(text="a", passed=True), Check(text="b", passed=False)]) == (
        "partly",
        "b",
    )
    assert combine([Check(text="b", passed=False)])[0] == "not reproduced"


TINY = Protocol(name="tiny", description="test: 1 seed x 1 remap, tiny budgets", seeds=1,
                remaps=1, run=TINY_BUDGETS)  # fmt: skip


def test_reproduce_runs_a_claim_and_writes_the_report(tmp_path: Path) -> None:
    results = tmp_path / "results"
    claims = get_claims(["C10"])
    walls = reproduce.run_claims(claims, TINY, results, workers=1, log=lambda s: None)
    assert set(walls) == {"ilpo/MountainCarStochastic-v0"}
    directory = results / "tiny-mountaincarstochastic-v0"
    saved = read_sweep(directory)
    assert saved is not None and saved.status == "succeeded"
    # a finished member keeps what a committed result needs without its metrics.jsonl
    assert (directory / "ilpo-deterministic" / "seed-0" / "unique_latents.json").is_file()

    rep = reproduce.build(results, [TINY], command="test")
    report, data = tmp_path / "REPRODUCTION.md", tmp_path / "reproduction.json"
    reproduce.write_report(rep, report, data)
    again = Reproduction.model_validate_json(data.read_text())
    c10 = next(c for c in again.claims if c.id == "C10")
    assert c10.protocol == "tiny" and c10.verdict != "not run", c10.reason
    assert c10.sweeps == [directory.name] and len(c10.numbers) == 1
    number = c10.numbers[0]
    assert number.finished == 1 and number.mean is not None
    assert {c.verdict for c in again.claims if c.id != "C10"} == {"not run"}
    ref = again.sweeps[0]
    assert ref.finished == 1 and ref.return_curves["ilpo-deterministic"].steps  # figure data
    text = report.read_text()
    assert text == render_markdown(again)
    figure = tmp_path / "experiments" / "results" / "figures" / f"{directory.name}-return.svg"
    assert f"]({figure.relative_to(tmp_path)})" in text  # linked beside the report
    assert 'data-series="ILPO deterministic"' in figure.read_text()
    assert "| C10 | Stochastic environments do not change the collapse | Sec. 6.5, Fig. 9 |" in text
    assert "tiny: test: 1 seed x 1 remap" in text.replace("**", "")

    # Regression: a clone of the committed results (no metrics.jsonl, no weights) rebuilds the
    # same report; the unique-latent bands came from the local metrics.jsonl (every point)
    # instead of the kept unique_latents.json (every 8th) and differed there.
    for member in directory.glob("*/seed-*"):
        for path in member.iterdir():
            if path.name not in ("summary.json", "unique_latents.json"):
                path.unlink()
    clone = reproduce.build(results, [TINY], command="test")
    assert clone.sweeps[0].unique_latents == rep.sweeps[0].unique_latents
    assert clone.model_dump() == rep.model_dump()

    # --report-only on the same results with the real protocols: nothing of theirs ran
    assert reproduce.main(["--report-only", "--results", str(results), "--report", str(report),
                           "--data", str(data)]) == 0  # fmt: skip
    only = Reproduction.model_validate_json(data.read_text())
    assert {c.verdict for c in only.claims} == {"not run"}
    assert "python experiments/reproduce.py --report-only" in report.read_text()
    assert not figure.exists()  # the report no longer links the tiny sweep: its figure is gone


def test_an_unfinished_better_protocol_does_not_hide_a_decided_verdict() -> None:
    """Regression: with the paper-protocol LunarLander sweep half done, C4 went from the quick
    protocol's 'reproduced' to 'not run'. The decided verdict is kept, the paper sweep listed."""
    claim = get_claims(["C4"])[0]
    undecided = judge(claim, Evidence({}), "paper", ["paper-lunarlander-v3"])
    assert undecided.verdict == "not run"
    decided = undecided.model_copy(
        update={"verdict": "reproduced", "protocol": "quick", "sweeps": ["quick-lunarlander-v3"]}
    )
    protocol, result = choose_result([("paper", undecided), ("quick", decided)])  # type: ignore[misc]
    assert (protocol, result.verdict, result.protocol) == ("quick", "reproduced", "quick")
    assert result.sweeps == ["quick-lunarlander-v3", "paper-lunarlander-v3"]
    # a decided better protocol wins; with nothing decided, the best one's 'not run'
    assert choose_result([("paper", decided), ("quick", undecided)])[1].verdict == "reproduced"  # type: ignore[index]
    assert choose_result([("paper", undecided), ("quick", undecided)])[0] == "paper"  # type: ignore[index]
    assert choose_result([]) is None
    paper = SweepRef(key="paper-lunarlander-v3", env="LunarLander-v3", protocol="paper",
                     path="experiments/results/paper-lunarlander-v3",
                     config=env_sweep("LunarLander-v3", PROTOCOLS["paper"]), finished=24,
                     members=48)  # fmt: skip
    rep = Reproduction(command="test", protocols={}, claims=[result], sweeps=[paper])
    assert (
        "Sweep `experiments/results/paper-lunarlander-v3` (paper protocol, unfinished: not "
        "judged yet): 24 of 48 members finished" in render_markdown(rep)
    )


def test_a_report_reads_the_finished_members_only() -> None:
    """Regression: the report's unique-latent bands of a group with no finished seed were the
    partial curves of its running members (files a clone of the repository does not have)."""
    running = summary_of(MC, {"ilpo-deterministic": [-200.0]})
    curve = Curve(steps=[10, 20], values=[3.0, 2.0])
    unique = UniqueLatents.model_validate(
        {"points": 2, "final": 2.0, "mean": 2.5, "min": 2.0, "curve": curve.model_dump()}
    )
    done = running.members[0].model_copy(update={"unique_latents": unique, "return_curve": curve})
    live = done.model_copy(update={"group": "ilpo-noisy", "expert": "noisy", "status": "running"})
    summary = aggregate(MC, [done, live])
    by_group = {g.group: g for g in summary.groups}
    assert by_group["ilpo-noisy"].unique_latents.steps  # the live view shows the partial run
    report = {g.group: g for g in finished_only(summary).groups}
    assert report["ilpo-noisy"].unique_latents.steps == []
    assert report["ilpo-noisy"].return_curve.steps == []
    assert (
        report["ilpo-deterministic"].unique_latents == by_group["ilpo-deterministic"].unique_latents
    )
    assert report["ilpo-noisy"].seeds == 1 and report["ilpo-noisy"].finished == 0


def test_the_analysis_page_shows_the_papers_table_1() -> None:
    """static/js/analysis-data.js repeats Table 1 for the browser: it must stay the paper's."""
    import json
    import re

    text = (ROOT / "static" / "js" / "analysis-data.js").read_text()
    body = re.search(r"export const PAPER_TABLE1 = (\{.*?\});", text, re.S)
    assert body is not None
    js = json.loads(re.sub(r",\s*}", "}", body.group(1)))
    assert {k: tuple(v) for k, v in js.items()} == PAPER_TABLE1
    assert PAPER_PONG in js and OUR_PONG not in js
