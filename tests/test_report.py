"""The diagnosis report: self-contained HTML, PNG figures, plotting functions (issue 6 item 5)."""

import base64
import html
import re
from html.parser import HTMLParser

import numpy as np
import pytest
from matplotlib.figure import Figure

import fitting
from conftest import TABLE1 as TABLE1_SIMULATION
from conftest import hidden_record
from fitting import (
    effect_sizes,
    format_estimate,
    plot_coefficient_curve,
    plot_lissajous,
    plot_residual_spectrum,
    plot_residuals,
    plot_time_history,
    write_report,
)
from fitting._plots import (
    CURVES,
    coefficient_curve,
    coefficient_figure,
    correlation_figure,
    history_figure,
    lissajous_figure,
    max_delta,
    residual_figure,
    residual_spectrum,
)
from fitting._report import SECTIONS
from synth import simulate

RIG = fitting.default_rig()
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def friction():
    record = hidden_record({"coulomb_friction_pitch": 0.2}, seed=1)
    return record, fitting.diagnose(record, RIG)


@pytest.fixture(scope="module")
def short():
    # 1 s holds 1.7 cycles of the yaw mode: too short to judge
    return fitting.diagnose(hidden_record({"coulomb_friction_pitch": 0.3}, seed=6, duration=1.0),
                            RIG)  # fmt: skip


def _images(page):
    return re.findall(r'<img src="data:image/png;base64,([A-Za-z0-9+/=]+)"', page)


def test_judged_report_is_self_contained(friction, tmp_path):
    _, d = friction
    assert d.judged and d.effects == ("coulomb_friction_pitch",)
    path = write_report(d, tmp_path)
    assert path == tmp_path / "report.html"
    page = path.read_text(encoding="utf-8")
    # the verdict sentence comes first, before any table or figure
    verdict = page.index(html.escape(d.summary))
    assert verdict < page.index("<table") and verdict < page.index("<img")
    # candidate table: every candidate fitted or screened, the selected one marked
    assert "<h2>Candidates</h2>" in page
    for c in d.candidates:
        assert f'<td class="l">{c["effect"]}</td>' in page
    assert re.search(r'<tr class="selected">\s*<td class="l">1</td>\s*'
                     r'<td class="l">coulomb_friction_pitch</td>', page)  # fmt: skip
    # coefficient table with the shift in sigmas, gain, readings, remaining structure
    assert f">{d.shifts['Cmq0']['sigmas']:+.1f}</td>" in page
    assert f"{d.gain['srsq_reduction_pct']:.1f} % less" in page
    assert "friction torque" in page
    assert "<h2>Remaining structure</h2>" in page and "white" in page
    assert "Ljung-Box" in page
    # every figure is a PNG file and the very same bytes are embedded in the page
    files = sorted(p.name for p in tmp_path.glob("*.png"))
    assert files == ["coefficients.png", "correlation.png", "history_1.png", "lissajous_1.png",
                     "residuals_1.png"]  # fmt: skip
    embedded = [base64.b64decode(s) for s in _images(page)]
    assert len(embedded) == len(files)
    on_disk = {(tmp_path / f).read_bytes() for f in files}
    assert set(embedded) == on_disk
    for data in on_disk:
        assert data.startswith(PNG_SIGNATURE)
    # no link to anything outside the page
    assert not re.search(r'(src|href)="(?!data:)', page)


def test_png_files_decode(friction, tmp_path):
    from matplotlib.image import imread

    _, d = friction
    write_report(d, tmp_path)
    for path in tmp_path.glob("*.png"):
        image = imread(path)
        assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 300, path.name
        assert image.std() > 0.05, path.name  # not blank


def test_report_figures_are_the_pixels_savefig_draws(friction):
    """The report draws each figure once on its canvas (savefig lays a figure with a layout
    engine out in a draw of its own first): the picture is savefig's, pixel for pixel."""
    import io

    from matplotlib.image import imread

    from fitting._html import png
    from fitting._plots import DPI

    _, d = friction
    b, e = d.baseline, d.extended
    for make in (lambda: history_figure(b, e, 0), lambda: residual_figure(b, e, 0),
                 lambda: lissajous_figure(b, e, 0), lambda: coefficient_figure(b, e),
                 lambda: correlation_figure(e)):  # fmt: skip
        saved = io.BytesIO()
        make().savefig(saved, format="png", dpi=DPI)
        saved.seek(0)
        np.testing.assert_array_equal(imread(io.BytesIO(png(make()))), imread(saved))


def test_null_verdict_report_shows_the_baseline_alone(tmp_path):
    d = fitting.diagnose(hidden_record({}, seed=11), RIG)
    assert d.judged and d.effects == ()
    page = write_report(d, tmp_path).read_text(encoding="utf-8")
    assert html.escape(d.summary) in page and "<h2>Candidates</h2>" in page
    assert "No effect named: the baseline is the final model." in page
    assert "<th>extended</th>" not in page  # nothing to compare the baseline with
    ax = plot_time_history(d.baseline, d.extended)
    labels = [ln.get_label() for ln in ax.lines if not ln.get_label().startswith("_")]
    assert labels == ["measured", "baseline fit"]


def test_unjudged_report_has_the_statement_and_the_baseline_only(short, tmp_path):
    assert not short.judged
    page = write_report(short, tmp_path).read_text(encoding="utf-8")
    assert html.escape(short.summary) in page
    assert short.summary.startswith("No verdict: no axis can be judged")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["history_1.png", "report.html"]
    assert len(_images(page)) == 1
    assert "Candidates" not in page and "<table" not in page


def test_failed_baseline_report_says_so(tmp_path):
    t = np.arange(750) / 250.0
    flat = fitting.record_from_arrays(t, np.zeros_like(t), np.zeros_like(t))
    d = fitting.diagnose(flat, RIG)
    assert not d.judged and not d.baseline
    page = write_report(d, tmp_path).read_text(encoding="utf-8")
    assert html.escape(d.summary) in page
    assert "the baseline fit failed, so no prediction is drawn" in page
    assert sorted(p.name for p in tmp_path.iterdir()) == ["history_1.png", "report.html"]
    # a failed fit's last iterate is never drawn as if it were a fit
    ax = plot_time_history(d.baseline)
    assert [ln.get_label() for ln in ax.lines if not ln.get_label().startswith("_")] == ["measured"]


def test_report_escapes_record_names(friction, tmp_path):
    record, _ = friction
    named = fitting.record_from_arrays(record.t, record.alpha, record.beta, name="<b>&run")
    d = fitting.diagnose(named, RIG, candidates=["coulomb_friction_pitch"], holdout=0)
    page = write_report(d, tmp_path).read_text(encoding="utf-8")
    assert "&lt;b&gt;&amp;run" in page and "<b>&run" not in page


def test_missing_folder_is_refused(friction, tmp_path):
    _, d = friction
    with pytest.raises(FileNotFoundError, match="report folder does not exist"):
        write_report(d, tmp_path / "absent")


def test_plotting_functions_draw_on_the_axes_given(friction):
    _, d = friction
    b, e = d.baseline, d.extended
    fig = Figure()
    axes = fig.subplots(2, 3).ravel()
    calls = [
        lambda ax: plot_time_history(b, e, record=0, channel=0, ax=ax),
        lambda ax: plot_residuals(e, record=0, channel=1, ax=ax),
        lambda ax: plot_residual_spectrum(b, e, record=0, channel=0, ax=ax),
        lambda ax: plot_lissajous(b, e, record=0, ax=ax),
        lambda ax: plot_coefficient_curve(b, e, name="Cmq", ax=ax),
    ]
    for ax, call in zip(axes, calls, strict=False):
        assert call(ax) is ax
        assert len(ax.lines) >= 2  # the data or residuals, and a fit or the zero line
    # time history: measured, baseline and extended, in degrees
    line = axes[0].lines[0]
    np.testing.assert_allclose(line.get_ydata(), np.degrees(b.predicted[0][:, 0]
                                                            + b.residuals[0][:, 0]))  # fmt: skip
    # the spectrum marks both modal frequencies
    modal = fitting._diagnose.modal_frequencies(b)
    marked = [ln.get_xdata()[0] for ln in axes[2].lines if ln.get_label().endswith("Hz")]
    np.testing.assert_allclose(sorted(marked), sorted(modal.values()))
    # C(delta): a +-2 sigma band per fit
    assert len(axes[4].collections) == 2


def test_plotting_functions_make_their_own_figure(friction):
    _, d = friction
    b = d.baseline
    for call in (plot_time_history, plot_residuals, plot_residual_spectrum, plot_lissajous,
                 plot_coefficient_curve):  # fmt: skip
        ax = call(b)
        assert isinstance(ax.figure, Figure)
        ax.figure.canvas.draw()  # an Agg canvas is attached: it renders without pyplot


def test_coefficient_band_matches_sampled_coefficients(friction):
    _, d = friction
    result = d.extended
    rng = np.random.default_rng(21)
    names = fitting.COEFFICIENT_NAMES
    samples = rng.multivariate_normal(
        [result.coefficients_values[c] for c in names], result.coefficients_covariance, 40_000
    )
    delta = np.array([0.0, 0.3, 0.7])
    for name, (c0, c2, _) in CURVES.items():
        value, std = coefficient_curve(result, name, delta)
        drawn = samples[:, names.index(c0)] + samples[:, names.index(c2)] * delta[:, None] ** 2
        np.testing.assert_allclose(value, drawn.mean(axis=1),
                                   atol=4 * std.max() / np.sqrt(40_000))  # fmt: skip
        # sampled std of 40 000 draws scatters by 1/sqrt(2N) = 0.35 %: 2 % is > 5 of those
        np.testing.assert_allclose(std, drawn.std(axis=1), rtol=0.02)


def test_curves_in_degrees_describe_the_same_physics(friction):
    record, _ = friction
    deg_rig = fitting.rig_from_dict(
        {
            "units": {"system": "imperial", "polynomial_angle": "deg"},
            "flow": {"speed": RIG.speed, "dynamic_pressure": RIG.dynamic_pressure},
            "model": {"reference_length": RIG.reference_length, "Iy": RIG.Iy, "Iz": RIG.Iz},
        }
    )
    in_rad, in_deg = fitting.fit(record, RIG), fitting.fit(record, deg_rig)
    delta_rad = np.linspace(0.0, max_delta(in_rad), 5)
    for name in CURVES:
        v_rad, s_rad = coefficient_curve(in_rad, name, delta_rad)
        v_deg, s_deg = coefficient_curve(in_deg, name, np.degrees(delta_rad))
        # the same fit reported per deg^2: identical curve up to the estimator's tolerance
        np.testing.assert_allclose(v_deg, v_rad, rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(s_deg, s_rad, rtol=1e-4)
    ax = plot_coefficient_curve(in_deg)
    assert ax.get_xlim()[1] == pytest.approx(np.degrees(max_delta(in_deg)))
    assert ax.get_xlabel() == r"$\delta$ [deg]"


def test_max_delta_and_spectrum_from_the_record(friction):
    record, d = friction
    expected = np.nanmax(np.hypot(record.alpha, record.beta))
    assert max_delta(d.baseline) == pytest.approx(expected, rel=1e-12)
    # a pure 3.3 Hz sine peaks at 3.3 Hz; missing samples are bridged
    t = np.arange(750) / 250.0
    v = 0.01 * np.sin(2 * np.pi * 3.3 * t)
    v[100:110] = np.nan
    f, p = residual_spectrum(t, v)
    # periodogram bins are 1/3 Hz apart: the peak is the nearest bin
    assert f[np.argmax(p)] == pytest.approx(3.3, abs=1 / 6)


def test_no_pyplot_and_no_global_matplotlib_state(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    script = f"""
import sys
sys.path.insert(0, {str(Path(__file__).parent)!r})
import matplotlib
import fitting
from conftest import hidden_record
from fitting._report import write_report
# raw values: reading rcParams["backend"] would itself import pyplot
before = dict(dict.items(matplotlib.rcParams))
d = fitting.diagnose(hidden_record({{}}, seed=6, duration=1.0), fitting.default_rig())
write_report(d, {str(tmp_path)!r})
assert "matplotlib.pyplot" not in sys.modules
assert dict(dict.items(matplotlib.rcParams)) == before
"""
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "report.html").exists()


# ---------------------------------------------------------------- the page an engineer reads


class _Page(HTMLParser):
    """Section ids in order, and each table's header cells."""

    def __init__(self):
        super().__init__()
        self.sections, self.headers = [], []
        self._in_th = False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "section":
            self.sections.append(attrs.get("id"))
        elif tag == "table":
            self.headers.append([])
        elif tag == "th":
            self._in_th = True
            self.headers[-1].append("")

    def handle_endtag(self, tag):
        if tag == "th":
            self._in_th = False

    def handle_data(self, data):
        if self._in_th:
            self.headers[-1][-1] += data


@pytest.fixture(scope="module")
def two_records():
    records = [hidden_record({"coulomb_friction_pitch": 0.2}, seed=s) for s in (21, 22)]
    return records, fitting.diagnose(records, RIG)


@pytest.fixture(scope="module")
def two_record_page(two_records, tmp_path_factory):
    """The report of the two-record diagnosis, written once: (folder, page text, provenance)."""
    records, d = two_records
    folder = tmp_path_factory.mktemp("two_record_report")
    about = fitting.provenance(records, sources=["r1/angles.csv", "r2/angles.csv"], rig="rig.toml")
    page = write_report(d, folder, provenance=about).read_text(encoding="utf-8")
    return folder, page, about


def _parse(page):
    parser = _Page()
    parser.feed(page)
    return parser


def test_two_record_page_has_every_section_and_units_in_every_table(two_records, two_record_page):
    _, d = two_records
    assert d.judged and d.effects == ("coulomb_friction_pitch",)
    folder, page, about = two_record_page
    parsed = _parse(page)
    assert tuple(parsed.sections) == SECTIONS
    # every table says in its header what its numbers are in: a [unit] or a unit column
    assert len(parsed.headers) >= 10
    for header in parsed.headers:
        assert any("[" in h or h == "unit" for h in header), header
    # provenance: sources, rig, both record names, the version
    head = page[page.index('id="provenance"') : page.index('id="verdict"')]
    for text in ("r1/angles.csv", "r2/angles.csv", "rig.toml", "seed21", "seed22",
                 about["stabfit_version"]):  # fmt: skip
        assert text in head
    # the final-model table: each coefficient with its Cramér-Rao bound, named as such
    final = page[page.index('id="final-model"') : page.index('id="correlation"')]
    assert "Cramér-Rao 1σ" in final and "1σ [% of value]" in final
    for c in fitting.COEFFICIENT_NAMES:
        value, std = format_estimate(*d.extended.coefficients[c])
        assert f"<td>{value}</td>\n<td>{std}</td>" in final, c
    assert "1/rad³" in final and "coulomb_friction_pitch.F" in final
    assert "seed21" in final and "seed22" in final  # initial conditions of both records
    # one history and one residual figure per record
    names = sorted(p.name for p in folder.glob("*.png"))
    assert names == ["coefficients.png", "correlation.png", "history_1.png", "history_2.png",
                     "lissajous_1.png", "lissajous_2.png", "residuals_1.png",
                     "residuals_2.png"]  # fmt: skip


def test_estimates_keep_the_digits_sigma_supports():
    assert format_estimate(-60.0006123, 0.00042) == ("-60.00061", "0.00042")
    assert format_estimate(-2205.91, 52.3) == ("-2206", "52")
    assert format_estimate(0.1002252, 0.00019) == ("0.10023", "0.00019")
    assert format_estimate(4.2773, 4.3) == ("4.3", "4.3")
    assert format_estimate(5.111e-05, 1.9e-07) == ("5.111e-05", "1.9e-07")
    assert format_estimate(1.5, float("nan")) == ("1.5", "–")


def test_shift_marked_only_when_both_significant_and_large(two_records, two_record_page):
    _, d = two_records
    _, page, _ = two_record_page
    table = page[page.index('id="coefficients"') : page.index('id="gain"')]
    for c in fitting.COEFFICIENT_NAMES:
        row = re.search(rf"<tr>\s*<td class=\"l\">{c}</td>(.*?)</tr>", table, re.S).group(1)
        s = d.shifts[c]
        pct = 100 * s["change"] / abs(s["baseline"])
        expected = abs(s["sigmas"]) >= 2 and abs(pct) >= 1
        assert ('class="moved"' in row) == expected, (c, s["sigmas"], pct)
        assert f"{s['sigmas']:+.1f}" in row and f"{pct:+.3g}" in row  # both sigma and %


def test_effect_size_against_the_damping_moment_from_the_truth():
    """The share of the damping moment a hidden velocity-squared damping takes, from truth."""
    c = 0.1  # [1/rad], the demo's magnitude
    motion = simulate(TABLE1_SIMULATION, initial=np.radians([28.0, 0.0, 28.0, 0.0]),
                      effects={"quadratic_damping_pitch": {"c": c}}, duration=3.0,
                      frame_rate=250.0)  # fmt: skip
    rng = np.random.default_rng(5)
    # tracked film's noise level (the demo's tracker reaches ~0.001 deg): c is pinned to ~1 %
    noise = np.radians(0.005)
    n = len(motion.t)
    record = fitting.record_from_arrays(motion.t, motion.alpha + rng.normal(0, noise, n),
                                        motion.beta + rng.normal(0, noise, n))  # fmt: skip
    result = fitting.fit(record, RIG, effects=["quadratic_damping_pitch"])
    assert result.success, result.message
    (size,) = effect_sizes(result)
    # truth, written out: the effect adds c alpha'^2 to alpha'', the damping moment is
    # (K1 + K2 delta^2) alpha' with the Table-1 K's of the seed rig
    K = fitting.coefficients_to_K(TABLE1_SIMULATION, RIG)
    x = motion.states
    d2 = x[:, 0] ** 2 + x[:, 2] ** 2
    effect = c * np.max(x[:, 1] ** 2)
    damping = np.max(np.abs((K["K1"] + K["K2"] * d2) * x[:, 1]))
    assert size["axis"] == "pitch" and size["competes_with"] == "aerodynamic damping moment"
    # the share scales with the fitted c: 3 of its sigmas, plus 1 % for the peak rate read
    # off the fitted prediction and the fitted K1, K2 (both known to better than 0.5 %)
    fitted, sigma = result.parameters["quadratic_damping_pitch.c"]
    rel = 3 * sigma / fitted + 0.01
    assert size["share_pct"] == pytest.approx(100 * effect / damping, rel=rel)
    assert size["peak_torque"] == pytest.approx(effect * RIG.Iy, rel=rel)
    assert size["competing_peak_torque"] == pytest.approx(damping * RIG.Iy, rel=0.01)
    assert rel < 0.05  # the check has teeth: a 5 % error in the share would be caught


def test_spectrum_reaches_nyquist_and_marks_the_reported_peaks(friction):
    _, d = friction
    ax = plot_residual_spectrum(d.baseline, d.extended, channel=0, peaks=[8.48, 124.5])
    # 250 frames/s: Nyquist at 125 Hz
    assert ax.get_xlim()[1] == pytest.approx(125.0, abs=0.5)
    marked = [ln.get_xdata()[0] for ln in ax.lines if ln.get_marker() == "v"]
    # marks sit on the nearest periodogram bin (1/3 Hz apart)
    np.testing.assert_allclose(marked, [8.48, 124.5], atol=1 / 3)
    assert any(p.get_label() == "white-noise 95 % band" for p in ax.patches)


def test_residuals_of_each_model_on_their_own_scale(friction):
    _, d = friction
    fig = residual_figure(d.baseline, d.extended, 0)
    axes = fig.axes
    baseline_span = np.ptp(axes[0].get_ylim())
    final_span = np.ptp(axes[1].get_ylim())
    # friction leaves a baseline residual several times the noise; the final one is noise
    assert final_span < 0.7 * baseline_span
    assert axes[0].lines[0].get_label() == "baseline"
    assert axes[1].lines[0].get_label() == "baseline + coulomb friction pitch"


def test_time_history_draws_model_lines_over_light_markers(friction):
    _, d = friction
    ax = plot_time_history(d.baseline, d.extended, window=(2.0, 3.0))
    measured_line, *fits = ax.lines[:3]
    assert measured_line.get_alpha() < 0.5 and measured_line.get_linestyle() == "None"
    assert all(f.get_zorder() > measured_line.get_zorder() for f in fits)
    assert ax.get_xlim() == (2.0, 3.0)
    assert np.all(measured_line.get_xdata() >= 2.0)


def _screenshot_tool():
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "tools" / "report_screenshots.py"
    spec = importlib.util.spec_from_file_location("report_screenshots", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.slow
def test_screenshot_of_a_two_record_report_in_chromium(two_record_page, tmp_path):
    """The page renders in a real browser with its figures (skips without chromium)."""
    from PIL import Image

    tool = _screenshot_tool()
    if tool.find_browser() is None:
        pytest.skip("chromium absent (apt-get install chromium); tools/report_screenshots.py")
    folder, _, _ = two_record_page
    files = tool.screenshot(folder / "report.html", tmp_path / "shot.png", width=1400)
    image = np.asarray(Image.open(files[0]).convert("RGB")).astype(int)
    # thirteen sections with eight figures of 400-700 px each: a page many screens long
    assert image.shape[1] == 1400 and image.shape[0] > 6000
    assert len(files) - 1 == -(-image.shape[0] // tool.SLICE)

    def share(rgb):
        return np.mean(np.all(np.abs(image - rgb) < 40, axis=-1))

    # the figures are there: the baseline's orange and the final model's blue lines, the
    # verdict's pale blue box
    assert share((255, 127, 14)) > 1e-4  # tab:orange
    assert share((31, 119, 180)) > 1e-3  # tab:blue
    assert share((238, 244, 250)) > 1e-3  # .verdict background


def test_a_one_axis_release_draws_its_measured_curves(recwarn):
    # the locked axis has no residuals: the delta range came out NaN (an all-NaN nanmax
    # warning on stderr) and coefficients.png was four empty axes over 0..1
    motion = simulate(TABLE1_SIMULATION, rig=RIG, initial=(np.radians(20.0), 0.0, 0.0, 0.0),
                      frame_rate=250.0, duration=3.0)  # fmt: skip
    rng = np.random.default_rng(5)
    alpha = motion.alpha + rng.normal(0.0, np.radians(0.03), len(motion.t))
    result = fitting.fit(fitting.record_from_arrays(motion.t, alpha, None), RIG)
    assert result
    assert max_delta(result) == pytest.approx(np.max(np.abs(alpha)), rel=1e-12)
    fig = coefficient_figure(result)
    pitch = {ax.get_ylabel().split(" [")[0]: ax for ax in fig.axes if ax.lines}
    cma = next(ax for label, ax in pitch.items() if label == CURVES["Cma"][2])
    assert np.isfinite(cma.lines[0].get_ydata()).all()
    assert cma.get_xlim()[1] == pytest.approx(np.max(np.abs(alpha)))  # rad rig
    assert not [w for w in recwarn if issubclass(w.category, RuntimeWarning)]
