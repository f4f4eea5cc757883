import re

import numpy as np
import pytest

import fitting
from fitting import InputError


def write(tmp_path, text, name="angles.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def rows(n=12, fmt="{t},{a},{b}"):
    return "\n".join(fmt.format(t=i * 0.004, a=0.01 * i, b=-0.02 * i) for i in range(n))


def test_radians_with_comments_missing_and_sigma(tmp_path):
    body = rows(12, "{t},{a},{b},1e-4,2e-4,ok")
    lines = body.splitlines()
    lines[3] = "0.012,,-0.06,,2e-4,partial"
    text = "# camera: synthetic\nt_s,alpha_rad,beta_rad,sigma_alpha_rad,sigma_beta_rad,quality\n"
    record = fitting.load_record(write(tmp_path, text + "\n".join(lines)))
    assert len(record) == 12
    assert np.isnan(record.alpha[3]) and record.beta[3] == pytest.approx(-0.06)
    assert record.sigma_alpha[0] == 1e-4 and record.sigma_beta[5] == 2e-4
    assert record.quality[3] == "partial"
    assert record.comments == ("camera: synthetic",)
    assert record.name == "angles"


def test_degrees_are_converted(tmp_path):
    text = "frame,t_s,alpha_deg,beta_deg\n" + rows(12, "7,{t},{a},{b}")
    record = fitting.load_record(write(tmp_path, text))
    assert record.alpha[5] == pytest.approx(np.radians(0.05))
    assert record.beta[5] == pytest.approx(np.radians(-0.10))
    assert record.frame[0] == 7


def test_record_from_arrays_validates():
    t = np.arange(20) * 0.01
    record = fitting.record_from_arrays(t, np.sin(t), np.cos(t))
    assert record.measured.shape == (20, 2)
    with pytest.raises(InputError, match="does not increase"):
        fitting.record_from_arrays(t[::-1], np.sin(t), np.cos(t))


HEADER = "t_s,alpha_rad,beta_rad\n"


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "no header row"),
        ("# only a comment\n", "no header row"),
        ("time,alpha_rad,beta_rad\n" + rows(), "missing column 't_s'"),
        ("t_s,alpha,beta_rad\n" + rows(), "column 'alpha' is not understood; name it 'alpha_rad'"),
        ("t_s,frame\n" + rows(12, "{t},1"), "missing column 'alpha_rad' or 'beta_rad'"),
        (
            "t_s,alpha_rad,beta_rad,alpha_deg\n" + rows(12, "{t},{a},{b},1"),
            "both alpha_rad and alpha_deg",
        ),
        (HEADER + rows().replace("0.03,", "abc,", 1), "'abc' is not a number"),
        (HEADER + rows().replace("0.03,", "nan,", 1), "is not finite"),
        (HEADER + rows() + "\n0.0,0.1,0.1", "does not increase"),
        (HEADER + rows(5), "5 samples; at least 10"),
        (HEADER + rows(12, "{t},,{b}"), "channel alpha_rad has no values"),
        (HEADER + rows(12, "{t},{a}"), "has 2 cells, the header has 3"),
        (HEADER + rows(12, ",{a},{b}"), "time t_s is empty"),
        (
            "t_s,alpha_rad,beta_rad,sigma_alpha_rad,sigma_beta_rad\n"
            + rows(12, "{t},{a},{b},-1,1"),
            "sigma_alpha_rad must be positive",
        ),
        (
            "t_s,alpha_rad,beta_rad,sigma_alpha_rad\n" + rows(12, "{t},{a},{b},1"),
            "sigma_alpha is given without sigma_beta; give both or neither",
        ),
    ],
)
def test_bad_records(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(InputError) as err:
        fitting.load_record(path)
    assert message in str(err.value)
    assert str(path) in str(err.value)
    assert "\n" not in str(err.value)


def test_binary_and_missing_files(tmp_path):
    path = tmp_path / "junk.csv"
    path.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError, match="not a text CSV file"):
        fitting.load_record(path)
    with pytest.raises(InputError, match="angles file not found"):
        fitting.load_record(tmp_path / "absent.csv")


def test_bad_line_is_named(tmp_path):
    text = "# comment\n" + HEADER + rows().replace("0.03,", "x,", 1)
    with pytest.raises(InputError, match="line 6, column 'alpha_rad'"):
        fitting.load_record(write(tmp_path, text))


def test_csv_round_trip(tmp_path):
    t = np.arange(15) * 0.004
    alpha = np.sin(t) + 1e-17
    alpha[4] = np.nan
    record = fitting.record_from_arrays(t, alpha, np.cos(t), sigma_alpha=np.full(15, 1e-4),
                                        sigma_beta=np.full(15, 2e-4))  # fmt: skip
    path = write(tmp_path, fitting.record_csv(record, comments=["made by a test"]))
    back = fitting.load_record(path)
    assert back.comments == ("made by a test",)
    np.testing.assert_array_equal(back.alpha, record.alpha)  # repr() keeps every bit
    np.testing.assert_array_equal(back.sigma_beta, record.sigma_beta)


def test_rows_without_a_frame_number_round_trip(tmp_path):
    text = "frame,t_s,alpha_rad,beta_rad\n" + rows(12, "7,{t},{a},{b}")
    text = text.replace("\n7,0.008,", "\n,0.008,")
    record = fitting.load_record(write(tmp_path, text))
    assert record.frame[2] == -1
    back = fitting.load_record(write(tmp_path, fitting.record_csv(record), "again.csv"))
    np.testing.assert_array_equal(back.frame, record.frame)
    assert fitting.record_csv(record).splitlines()[3].startswith(",0.008,")


def _reference_load(path):
    """The angles.csv contract read the plain way (whole text, csv module, a float per cell):
    the oracle of the streaming reader."""
    import csv

    text = path.read_text(encoding="utf-8-sig")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]
    table = list(csv.reader(lines))
    header = [h.strip() for h in table[0]]
    return {name: [row[k].strip() for row in table[1:]] for k, name in enumerate(header)}, [
        ln[1:].strip() for ln in text.splitlines() if ln.startswith("#")
    ]


@pytest.mark.parametrize("chunk", [40, 97, 1 << 21])
def test_streaming_reader_matches_a_plain_reading(tmp_path, monkeypatch, chunk):
    """Chunks of any size (boundaries inside every kind of line) give what a plain reading of
    the whole file gives: comments anywhere, blank lines, CRLF endings, a quoted cell, empty
    cells as missing samples, frames and quality flags."""
    monkeypatch.setattr("fitting._records._CHUNK_BYTES", chunk)
    rng = np.random.default_rng(8)
    out = ["# source: a film", "frame,t_s,alpha_rad,beta_rad,quality"]
    for i in range(60):
        a, b = (float(v) for v in rng.normal(0, 0.3, 2))
        cells = [str(i), repr(i * 0.004), repr(a), repr(b), "ok"]
        if i % 7 == 3:
            cells[2:4], cells[4] = ["", ""], "lost"
        if i == 20:
            cells[4] = '"partial"'
        if i == 31:
            cells[0] = ""  # a row without a frame number
        out.append(",".join(cells))
        if i in (10, 40):
            out += ["# a comment mid-file", "", "   "]
    path = tmp_path / "angles.csv"
    path.write_bytes("\r\n".join(out).encode() + b"\r\n")
    record = fitting.load_record(path)
    columns, comments = _reference_load(path)
    assert record.comments == tuple(comments)
    for key, values in (("t_s", record.t), ("alpha_rad", record.alpha), ("beta_rad", record.beta)):
        expected = [float(c) if c else np.nan for c in columns[key]]
        np.testing.assert_array_equal(values, expected)  # the same float parse: bit for bit
    assert list(record.quality) == [c.strip('"') for c in columns["quality"]]
    assert list(record.frame) == [int(c) if c else -1 for c in columns["frame"]]


@pytest.mark.parametrize("chunk", [64, 1 << 21])
def test_reading_reports_its_progress_to_the_end_of_the_file(tmp_path, monkeypatch, chunk):
    monkeypatch.setattr("fitting._records._CHUNK_BYTES", chunk)
    lines = ["# a film", "t_s,alpha_rad,beta_rad"]
    lines += [f"{i * 0.004!r},{0.01 * i!r},-0.02" for i in range(200)]
    path = write(tmp_path, "\n".join(lines) + "\n")
    heard = []
    record = fitting.load_record(path, progress=heard.append)
    # ASCII: the characters heard are the file's bytes, each once; small chunks are many calls
    assert sum(heard) == path.stat().st_size
    assert len(heard) > 1 if chunk < path.stat().st_size else len(heard) == 1
    plain = fitting.load_record(path)
    np.testing.assert_array_equal(record.alpha, plain.alpha)


@pytest.mark.parametrize("chunk", [50, 1 << 21])
@pytest.mark.parametrize(
    ("bad_line", "message"),
    [
        ("{t},zero,0.1", "line {n}, column 'alpha_rad': 'zero' is not a number"),
        ("{t},nan,0.1", "line {n}, column 'alpha_rad': 'nan' is not finite"),
        ("{t},0.1", "line {n} has 2 cells, the header has 3"),
        ("{t},0.1,200", "line {n}: beta = 200 rad is more than half a turn"),
    ],
)
def test_streaming_reader_names_the_line_of_the_file(
    tmp_path, monkeypatch, chunk, bad_line, message
):
    """Errors past the first chunk and after comment lines name the line as the file counts."""
    monkeypatch.setattr("fitting._records._CHUNK_BYTES", chunk)
    lines = ["# one", "# two", "t_s,alpha_rad,beta_rad"]
    lines += [f"{i * 0.004},0.01,0.02" for i in range(30)]
    lines.insert(20, "# a comment between the rows")
    n = 27
    lines[n - 1] = bad_line.format(t=lines[n - 1].split(",")[0])  # line n of the file
    path = write(tmp_path, "\n".join(lines) + "\n")
    with pytest.raises(InputError, match=re.escape(message.format(n=n))):
        fitting.load_record(path)


def test_angles_beyond_half_a_turn_are_refused_by_the_library(tmp_path):
    """One bound (pi rad) for files and arrays; degrees are converted first, so 179 deg in a
    _deg column is fine and 181 deg is not."""
    t = np.arange(20) * 0.004
    fitting.record_from_arrays(t, np.full(20, np.radians(179.0)), np.zeros(20))
    with pytest.raises(InputError, match="alpha = 3.15905 rad is more than half a turn"):
        fitting.record_from_arrays(t, np.full(20, np.radians(181.0)), np.zeros(20))
    text = "t_s,alpha_deg,beta_deg\n" + "\n".join(f"{x},0,181" for x in t)
    with pytest.raises(InputError, match="line 2: beta = 3.15905 rad"):
        fitting.load_record(write(tmp_path, text))


def test_special_files_are_refused_unopened(tmp_path):
    """A FIFO would block the open and /dev/zero never ends: one line, nothing read."""
    import os

    fifo = tmp_path / "angles.csv"
    os.mkfifo(fifo)
    for path in (fifo, "/dev/zero"):
        with pytest.raises(InputError, match="not a regular file"):
            fitting.load_record(path)


def test_a_long_file_reads_behind_a_bar_on_a_terminal(tmp_path, monkeypatch):
    import io

    import stabfit._inputs
    import stabfit._progress

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    terminal = Terminal()
    monkeypatch.setattr(stabfit._progress.sys, "stderr", terminal)
    monkeypatch.setattr(stabfit._inputs, "PROGRESS_BYTES", 0)  # every file counts as long
    lines = ["t_s,alpha_rad,beta_rad"] + [f"{i * 0.004!r},0.01,-0.02" for i in range(50)]
    path = write(tmp_path, "\n".join(lines) + "\n")
    (record,) = stabfit._inputs.load_records([path])
    assert len(record) == 50
    assert "read angles.csv" in terminal.getvalue()


@pytest.mark.parametrize(
    ("cells", "expected"),
    [
        ("0.012,,,bogus", "line 5, column 'quality': 'bogus' is not a flag; expected one of ok"),
        ("0.012,0.01,-0.06,lost", "line 5: quality 'lost' says the frame has no angles, but"),
        ("0.012,,-0.06,duplicate", "line 5: quality 'duplicate' says the frame has no angles"),
    ],
)
def test_quality_flags_are_the_trackers_and_agree_with_the_angles(tmp_path, cells, expected):
    # an unknown flag, or angles in a row whose flag says the frame has none (a lost mark
    # is an empty cell, never a value), were read and the row fitted
    lines = rows(12, "{t},{a},{b},ok").splitlines()
    lines[3] = cells
    text = "t_s,alpha_rad,beta_rad,quality\n" + "\n".join(lines)
    with pytest.raises(fitting.InputError, match=re.escape(expected)):
        fitting.load_record(write(tmp_path, text))


def test_a_frame_number_that_is_not_whole_names_its_line(tmp_path):
    text = "frame,t_s,alpha_rad,beta_rad\n" + rows(12, "7,{t},{a},{b}")
    text = text.replace("\n7,0.008,", "\n7.5,0.008,", 1)
    with pytest.raises(InputError, match=re.escape("line 4, column 'frame': '7.5' is not a whole")):
        fitting.load_record(write(tmp_path, text))


def test_a_one_axis_record_with_lost_rows_is_read(tmp_path):
    # docs/contracts.md: a one-axis release leaves out the locked axis's columns, and a lost
    # row is empty angle cells with its flag; the locked axis's zeros were taken for angles
    # in that row ("quality 'lost' says the frame has no angles, but the row has some")
    lines = rows(12, "{t},{a},ok").splitlines()
    lines[3] = lines[3].split(",")[0] + ",,lost"
    record = fitting.load_record(write(tmp_path, "t_s,alpha_rad,quality\n" + "\n".join(lines)))
    assert record.axes == ("alpha",) and np.isnan(record.alpha[3])
    assert np.count_nonzero(np.isnan(record.alpha)) == 1
    # and a lost row that keeps its measured axis's angle is still refused
    lines[3] = lines[3].replace(",,lost", ",0.01,lost")
    with pytest.raises(fitting.InputError, match="quality 'lost' says the frame has no angles"):
        fitting.load_record(write(tmp_path, "t_s,alpha_rad,quality\n" + "\n".join(lines)))
