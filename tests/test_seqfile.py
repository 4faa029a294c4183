"""The sequence-file parser (flowseq.seqfile)."""

from __future__ import annotations

import pytest

from flowseq.errors import FlowseqError, SequenceError
from flowseq.seqfile import looks_like_sequence_file, parse_sequence, read_sequence_file


@pytest.fixture
def frames(tmp_path):
    """Three empty frame files and a density file in a subfolder."""
    sub = tmp_path / "frames"
    sub.mkdir()
    for name in ("u0.nc", "u1.nc", "u2.txt", "rho2.txt", "with space.nc"):
        (sub / name).write_text("x")
    return tmp_path


def write(folder, text, name="seq.txt"):
    p = folder / name
    p.write_text(text)
    return p


def test_parse_frames_comments_period_and_paths(frames):
    p = write(
        frames,
        "# a pump\n\nperiod 0.5   # one revolution\n"
        "0.0 frames/u0.nc\n"
        "0.1   frames/u1.nc # second\n"
        "2e-1 frames/u2.txt frames/rho2.txt\n",
    )
    idx = read_sequence_file(p)
    assert idx.times == [0.0, 0.1, 0.2]
    assert idx.period == 0.5 and idx.period_line == 3
    assert [e.line for e in idx.entries] == [4, 5, 6]
    assert idx.entries[0].u_path == frames / "frames" / "u0.nc"
    assert idx.entries[0].rho_path is None
    assert idx.entries[2].rho_path == frames / "frames" / "rho2.txt"


def test_paths_are_relative_to_the_sequence_file_folder(frames, monkeypatch, tmp_path_factory):
    p = write(frames, "0 frames/u0.nc\n1 frames/u1.nc\n")
    monkeypatch.chdir(tmp_path_factory.mktemp("elsewhere"))
    idx = read_sequence_file(p)
    assert idx.entries[1].u_path.is_file()


def test_quoted_file_name_with_spaces(frames):
    p = write(frames, '0 "frames/with space.nc"\n1 frames/u1.nc\n')
    assert read_sequence_file(p).entries[0].u_path.name == "with space.nc"


def test_absolute_paths(frames):
    p = write(frames, f"0 {frames / 'frames' / 'u0.nc'}\n")
    assert read_sequence_file(p).entries[0].u_path == frames / "frames" / "u0.nc"


@pytest.mark.parametrize(
    "text, match",
    [
        pytest.param(
            "0 frames/u0.nc\n0 frames/u1.nc\n",
            r"seq.txt:2: time 0 is not greater than the time 0.0 on line 1; times must be strictly increasing",
            id="equal-times",
        ),
        pytest.param(
            "# c\n0.2 frames/u0.nc\n\n0.1 frames/u1.nc\n",
            r"seq.txt:4: time 0.1 is not greater than the time 0.2 on line 2",
            id="decreasing",
        ),
        pytest.param(
            "0 frames/u0.nc\n1 frames/nothere.nc\n",
            r"seq.txt:2: frame file .*nothere.nc does not exist",
            id="missing-frame",
        ),
        pytest.param(
            "0 frames/u0.nc frames/norho.txt\n", r"seq.txt:1: frame file .*norho.txt does not exist", id="missing-rho"
        ),
        pytest.param("zero frames/u0.nc\n", r"seq.txt:1: time 'zero' is not a number", id="bad-time"),
        pytest.param("nan frames/u0.nc\n", r"seq.txt:1: time 'nan' is not finite", id="nan-time"),
        pytest.param(
            "0 frames/u0.nc frames/u1.nc extra\n",
            r"seq.txt:1: expected '<time> <U-file> \[<rho-file>\]' or 'period <T>', got 4 token\(s\)",
            id="extra-tokens",
        ),
        pytest.param("0\n", r"seq.txt:1: expected .* got 1 token", id="no-file"),
        pytest.param(
            "period\n0 frames/u0.nc\n", r"seq.txt:1: a period line is 'period <T>', got 0 value", id="period-no-value"
        ),
        pytest.param("period x\n", r"seq.txt:1: period 'x' is not a number", id="period-bad"),
        pytest.param("period -1\n", r"seq.txt:1: period -1 must be positive", id="period-negative"),
        pytest.param(
            "period 1\nperiod 2\n", r"seq.txt:2: a second 'period' line \(the first is line 1\)", id="period-twice"
        ),
        pytest.param("# nothing\n\n", r"seq.txt: the sequence file lists no frame", id="empty"),
        pytest.param(
            "x y z U_x U_y U_z\n0 0 0 1 2 3\n",
            r"seq.txt:1: this is the header of a field file \('x y z \.\.\.'\), not a sequence file; read a single field with flowseq.read_field",
            id="field-file",
        ),
        pytest.param('0 "frames/u0.nc\n', r"seq.txt:1: cannot split the line .* close the quotes", id="open-quote"),
    ],
)
def test_errors_name_file_and_line(frames, text, match):
    p = write(frames, text)
    with pytest.raises(SequenceError, match=match):
        read_sequence_file(p)


def test_missing_sequence_file(tmp_path):
    with pytest.raises(SequenceError, match=r"nope.txt: no such sequence file"):
        read_sequence_file(tmp_path / "nope.txt")
    assert issubclass(SequenceError, FlowseqError)


def test_parse_without_file_checks():
    idx = parse_sequence("0 a.nc\n1 b.nc\n", "/some/where/seq.txt", check_files=False)
    assert str(idx.entries[1].u_path) == "/some/where/b.nc"
    assert idx.where(1) == "/some/where/seq.txt:2"


def test_looks_like_sequence_file(frames):
    assert looks_like_sequence_file(write(frames, "# c\n0 frames/u0.nc\n", "a.txt"))
    assert looks_like_sequence_file(write(frames, "period 2\n", "b.txt"))
    assert not looks_like_sequence_file(write(frames, "x y z U_x U_y U_z\n0 0 0 1 2 3\n", "c.txt"))
    assert not looks_like_sequence_file(write(frames, "0.5 0.5 0.5\n", "d.txt"))
    assert not looks_like_sequence_file(frames / "none.txt")


def test_thousand_frame_index(tmp_path):
    (tmp_path / "f.nc").write_text("x")
    text = "".join(f"{k * 0.01:.6f} f.nc\n" for k in range(1000))
    p = write(tmp_path, text)
    idx = read_sequence_file(p)
    assert len(idx.entries) == 1000
    assert idx.times[-1] == pytest.approx(9.99)
    assert all(e.u_path == tmp_path / "f.nc" for e in idx.entries)
