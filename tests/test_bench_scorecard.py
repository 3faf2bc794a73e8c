"""The scorecard that ends ``make bench`` reads each benchmark's figures where it writes them,
judges them against the issues' goals, and says what a run did not measure."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def scorecard() -> ModuleType:
    spec = importlib.util.spec_from_file_location("scorecard", ROOT / "bench" / "scorecard.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["scorecard"] = module
    spec.loader.exec_module(module)
    return module


def run_results(sc: ModuleType) -> dict[str, Any]:
    """A run's results as ``bench/run_all.py`` keeps them, in each benchmark's own shape."""

    def entry(figures: Any) -> dict[str, Any]:
        return {"exit_code": 0, "seconds": 1.0, "figures": figures}

    def scene(found: float, pos_m: float, request_s: float) -> dict[str, Any]:
        return {
            "found_rate": found,
            "false_positives": 0,
            "position_m": {"median": pos_m / 2, "p95": pos_m, "max": pos_m},
            "yaw_deg": {"median": 0.1, "p95": 0.2, "max": 0.3},
            "request_s": {"median": request_s / 2, "p95": request_s, "max": request_s},
        }

    return {
        sc.BUS: entry(
            [
                {"figure": "fleet ur10 start-up to ready [zygote]", "median_ms": 1030.0},
                {"figure": "fleet baxter start-up to ready [zygote]", "median_ms": 2600.0},
            ]
        ),
        sc.MOTION: entry({"through_fleet_ms": {"ur10": {"in process": 30.0, "one request": 33.0}}}),
        sc.SIM_SPEED: entry(
            [
                {"robot": "ur10", "executor_x_real": 44.0, "cpu_ratio": 0.9},
                {"robot": "baxter", "executor_x_real": 12.0, "cpu_ratio": 0.7},
            ]
        ),
        sc.CYCLE: entry(
            {
                "random": [
                    {"robot": "baxter", "seed": 7, "precise_rate": 1.0},
                    {"robot": "baxter", "seed": 8, "precise_rate": 0.985},
                ]
            }
        ),
        sc.EXECUTOR: {"exit_code": 1, "seconds": 1.0, "figures": None},  # it failed
        sc.PERCEPTION: entry(
            {
                "ur10": {
                    "single": scene(1.0, 0.0005, 0.100),
                    "clutter": scene(1.0, 0.001, 0.140),
                    "touching": scene(1.0, 0.0018, 0.160),
                }
            }
        ),
    }


def verdicts(sc: ModuleType, results: dict[str, Any]) -> dict[str, tuple[str, str]]:
    return {row[1]: (row[2], row[3]) for row in sc.rows(results)}


def test_each_figure_is_judged_against_its_goal(scorecard: ModuleType) -> None:
    v = verdicts(scorecard, run_results(scorecard))
    assert v["fleet start-up to ready"] == ("1.03 met", "2.6 NOT met")
    assert v["a grab's planning through the fleet − in process"] == ("3 met", "not measured")
    assert v["simulation speed in process, × real time"] == ("44 met", "12 NOT met")
    # the gap to bare closed since the first measurement: (0.9 − 0.39) / 0.61, (0.7 − 0.56) / 0.44
    gap = v["executor loop vs bare PyBullet loop per CPU s: the gap closed since 0.39 / 0.56"]
    assert gap == ("83.6 met", "31.8 NOT met")
    # the worst seed counts: 98.5 % misses the ≥ 99 % every seed asks for
    worst = v["within 2 mm / 1°, random pick-and-places in sequence (worst seed)"]
    assert worst == ("not measured", "98.5 NOT met")
    assert v["object_finder request p95, touching"] == ("160 NOT met", "not measured")
    assert v["single block position p95"] == ("0.5 met", "not measured")
    assert v["false positives, clutter scenes"][0] == "0 met"


def test_a_baseline_row_is_shown_but_not_judged(scorecard: ModuleType) -> None:
    results = run_results(scorecard)
    query = {
        "moving": {"p99_ms": 6.1},
        "floor": {"moving": {"p99_ms": 4.2}},
    }
    results[scorecard.EXECUTOR] = {
        "exit_code": 0,
        "seconds": 1.0,
        "figures": [{"robot": "ur10", "query": query, "idle_cpu": {}}],
    }
    rows = {row[1]: row for row in scorecard.rows(results)}
    assert rows["sim/get_model_state p99 during motion at --rate max"][2] == "6.1 NOT met"
    floor = rows["  the same to a service that does nothing, alternating with it: the floor"]
    assert floor[2:] == ("4.2 -", "not measured", "(baseline, same run)")


def test_a_failed_or_missing_benchmark_is_not_measured(scorecard: ModuleType) -> None:
    v = verdicts(scorecard, run_results(scorecard))
    assert v["sim/get_model_state p99 during motion at --rate max"] == (
        "not measured",
        "not measured",
    )
    floor = "  the same to a service that does nothing, alternating with it: the floor"
    assert v[floor] == ("not measured", "not measured")
    # a goal that names one robot only judges that one
    assert v["fleet at rest, all processes"] == ("not measured", "not measured")
    every = verdicts(scorecard, {})
    assert {cell for pair in every.values() for cell in pair} == {"not measured"}


def test_the_table_counts_what_missed(
    scorecard: ModuleType, capsys: pytest.CaptureFixture[str]
) -> None:
    missed = scorecard.print_scorecard(run_results(scorecard))
    out = capsys.readouterr().out
    assert missed == out.count("NOT met") == 5
    assert f"{missed} figure(s) not met" in out
