"""The one CSV table reader (stabfit_common): every reader of a CSV names the file's own lines."""

import os

import numpy as np
import pytest

import fitting
import tracking
from stabfit_common import InputError, csv_chunks, read_csv_table

TEXT = """\
# made by hand
frame,alpha_deg,beta_deg

0,0,0
# a note between rows
1,10,-5
2,x,0
"""


def test_rows_keep_their_file_line_numbers_and_comments(tmp_path):
    path = tmp_path / "angles.csv"
    path.write_text(TEXT)
    header, rows, lines, comments = read_csv_table(path, "known-angles", "alpha_rad")
    assert header == ["frame", "alpha_deg", "beta_deg"]
    assert rows == [["0", "0", "0"], ["1", "10", "-5"], ["2", "x", "0"]]
    assert lines == [4, 6, 7]  # the lines an editor shows, comments and blanks counted
    assert comments == ["made by hand", "a note between rows"]


def test_chunks_of_any_size_give_the_same_lines(tmp_path):
    rng = np.random.default_rng(5)
    body = [f"{i},{v:.6f}\n" if i % 7 else "# c\n" for i, v in enumerate(rng.normal(size=500))]
    path = tmp_path / "long.csv"
    path.write_text("n,v\n" + "".join(body))
    whole = read_csv_table(path, "angles", "n, v")
    for chunk in (16, 100, 4096):
        comments = []
        numbers, lines = [], []
        for n, part in csv_chunks(path, "angles", comments, chunk_bytes=chunk):
            numbers += n.tolist()
            lines += part
        assert numbers[1:] == whole[2] and len(comments) == len(whole[3])
        assert read_csv_table(path, "angles", "n, v", chunk_bytes=chunk) == whole


def test_the_callers_error_class_and_one_line(tmp_path):
    with pytest.raises(fitting.InputError, match=r"nope\.csv: motion file not found$"):
        read_csv_table(tmp_path / "nope.csv", "motion", "t_s", fitting.InputError)
    empty = tmp_path / "empty.csv"
    empty.write_text("# only a comment\n\n")
    with pytest.raises(InputError, match=r"empty\.csv: no header row; expected columns t_s$"):
        read_csv_table(empty, "angles", "t_s")
    binary = tmp_path / "bin.csv"
    binary.write_bytes(b"\xff\xfe\x00\x01")
    with pytest.raises(InputError, match=r"bin\.csv: not a text CSV file$"):
        read_csv_table(binary, "angles", "t_s")
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    with pytest.raises(InputError, match=r"pipe\.csv: not a regular file; give an angles CSV"):
        read_csv_table(fifo, "angles", "t_s")  # refused unopened: the open would block


def test_known_angles_errors_name_the_file_line(tmp_path):
    path = tmp_path / "truth.csv"
    path.write_text(TEXT)
    with pytest.raises(tracking.InputError, match=r"truth\.csv line 7: column 'alpha_deg' holds"):
        tracking.load_known_angles(path)
    path.write_text(TEXT.replace("2,x,0", "2,20,0"))
    known = tracking.load_known_angles(path)
    np.testing.assert_array_equal(known.frame, [0, 1, 2])
    np.testing.assert_allclose(np.degrees(known.alpha), [0, 10, 20], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.degrees(known.beta), [0, -5, 0], rtol=0, atol=1e-12)
