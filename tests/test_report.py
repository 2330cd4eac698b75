"""The report module: numbers as a person reads them, tables that say what is missing, charts, conclusions."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from eval.report import Column, LineChart, Report, Series, Table, nice_ticks, number, spread_text
from eval.world_model_report import compare
from eval.world_model_report import conclusion as world_model_conclusion

MEASURED = Path(__file__).resolve().parents[1] / "bench" / "measured"


def test_numbers_read_as_percent_counts_minutes_and_missing() -> None:
    assert number(0.4567, "percent", 1) == "45.7 %"
    assert number(2667.67, "count") == "2,668"
    assert number(600.0, "minutes", 1) == "10.0"
    assert number(None) == number(float("nan")) == "—"
    assert spread_text(0.5, 0.1, 3, "percent", 0) == "50 % ± 10 %"
    assert spread_text(0.5, 0.0, 1, "percent", 0) == "50 %"  # one seed has no spread


def test_table_footnotes_missing_values_once_and_transposes_one_row() -> None:
    columns = [Column("name", "run", kind="text"), Column("n", "samples to convergence", kind="count",
                                                           missing="did not converge"),
               Column("v", "success", kind="percent", spread="v_std"), Column("a", "a"), Column("b", "b")]
    rows = [{"name": "x", "n": None, "v": 0.5, "v_std": 0.1, "seeds": 3, "a": 1.0, "b": 2.0},
            {"name": "y", "n": None, "v": 0.9, "v_std": 0.0, "seeds": 1, "a": 1.0, "b": 2.0,
             "why": {"n": "stopped early"}}]
    page = Table(rows, columns, sentence="What it shows.").html()
    assert "None" not in page and page.count("—") == 2
    notes = re.findall(r"<li>(.*?)</li>", page)
    assert notes == ["did not converge", "stopped early", "one seed: no spread to show"]
    assert "50.00 % ± 10.00 %" in page and "90.00 %<sup" in page
    one = Table(rows[:1], columns).html()
    assert 'class="transposed"' in one and one.count("<tr>") == len(columns)


def test_ticks_are_whole_numbers_on_count_axes() -> None:
    ticks = nice_ticks(0, 7, integer=True)
    assert ticks and all(t == int(t) for t in ticks) and ticks[0] >= 0 and ticks[-1] <= 7
    assert nice_ticks(0.0, 1.0)[:3] == [0.0, 0.2, 0.4]


def test_chart_clips_bands_to_the_valid_range_and_names_reference_lines() -> None:
    chart = LineChart("t", "real samples", "success", y_percent=True, y_range=(0.0, 1.0), integer_x=True,
                      references=[(0.9, "convergence threshold")])
    chart.series = [Series("a", [0, 1000, 2000], [1.0, 0.9, 1.0], [0.3, 0.3, 0.3]),
                    Series("b", [0, 1000, 2000], [1.0, 0.9, 1.0])]
    svg = chart.svg("c1")
    top = 28  # the plot's top edge: a band above 100 % would reach above it
    ys = [float(y) for y in re.findall(r"[\d.]+,([\d.]+)", re.search(r'<polygon points="([^"]+)"', svg).group(1))]
    assert min(ys) >= top
    assert "convergence threshold (90 %)" in svg and 'data-toggle="c1-r0"' in svg
    assert "a lies under b" in svg  # identical curves are said, not hidden
    assert "real samples 1,000 → 90 % ± 30.0 %" in svg  # hover value


def test_page_links_metrics_and_opens_with_its_conclusion(tmp_path: Path) -> None:
    page = Report("Title", "The answer.").heading("Figures").text("body")
    html = page.write(tmp_path).read_text()
    assert html.index('class="conclusion">The answer.') < html.index("<h2>")
    assert '<a href="metrics.json">' in html and "<pre>" not in html


def test_world_model_comparison_counts_a_difference_only_beyond_the_noise() -> None:
    gan = {"model": "gan", "homography_error": 0.16, "error_std": 0.2, "scored": 500}
    assert compare(gan, {**gan, "model": "mse", "homography_error": 0.165}) == "alike"
    assert compare(gan, {**gan, "model": "mse", "homography_error": 0.30}) == "GAN better by 0.140"
    rows = [{**gan, "size": 2000}, {**gan, "model": "mse", "homography_error": 0.161, "size": 2000}]
    said = world_model_conclusion(rows, {"no_motion": {"error_mean": 0.68}})
    assert said.startswith("GAN ≈ MSE at every training size") and "2 of 2 beat predicting no motion" in said


def test_study_reports_of_the_measured_runs_say_what_they_show(tmp_path: Path) -> None:
    import json

    from eval.studies.mgh import write_report

    path = MEASURED / "mgh-study" / "metrics.json"
    if not path.exists():
        pytest.skip(f"{path} is not in this checkout")
    html = write_report(json.loads(path.read_text()), tmp_path).read_text()
    conclusion = re.search(r'class="conclusion">(.*?)</p>', html).group(1)
    assert "MGH converged in 2/3 seeds and DDPG-HER in 3/3" in conclusion
    assert "cannot separate the methods" in conclusion
    assert "None" not in html and "≈ 6,800" in html
