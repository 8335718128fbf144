"""The bounded loaders of enclose_env.util.safe_load and the target CSV's line bound (docs/reliability.md)."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
import yaml
from numpy.lib import format as npformat

from enclose_env import target_csv
from enclose_env.util import safe_load as sl


def test_yaml_without_aliases_or_deep_nesting_loads_as_safe_load():
    text = "a: 1\nb: [1, {c: two}]\nd: &anchor 3\n"  # an anchor alone is harmless
    assert sl.yaml_loads(text) == yaml.safe_load(text)


@pytest.mark.parametrize("text, needle", [
    ("a: &x [1, 2]\nb: *x\n", "line 2, column 4: the alias *x is not allowed"),
    ("base: &b {k: 1}\nother:\n  <<: *b\n", "the alias *b is not allowed"),
    ("v: " + "[" * 50_000 + "]" * 50_000, "nests deeper than 100 levels"),
    ("".join(" " * i + f"k{i}:\n" for i in range(300)) + " " * 300 + "k: 1\n", "nests deeper than 100 levels"),
])
def test_yaml_aliases_and_deep_nesting_are_refused_in_one_line(text, needle):
    with pytest.raises(sl.UnsafeDocumentError) as err:
        sl.yaml_loads(text, "f.yml")
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_yaml_syntax_errors_stay_yaml_errors():
    with pytest.raises(yaml.YAMLError):
        sl.yaml_loads("a: [1\n")


def test_files_are_refused_by_size_before_reading(tmp_path):
    p = tmp_path / "big.yml"
    p.write_text("a: 1\n" + "#" * 2000)
    with pytest.raises(sl.UnsafeDocumentError, match=r"is \d+ bytes, more than the allowed 1000"):
        sl.load_yaml(p, max_bytes=1000)
    assert sl.load_yaml(p) == {"a": 1}


def test_json_depth_and_constants():
    assert sl.json_loads('{"a": "[[[[{{{{", "b": [1, [2]]}') == {"a": "[[[[{{{{", "b": [1, [2]]}
    assert len(sl.json_loads("[" * 100 + "]" * 100)) == 1  # 100 levels: allowed
    for text in ("[" * 200_000 + "]" * 200_000, '{"a":' * 101 + "1" + "}" * 101):
        with pytest.raises(sl.UnsafeDocumentError, match="nests deeper than 100 levels"):
            sl.json_loads(text, "run file")
    assert np.isnan(sl.json_loads("[NaN]")[0])  # allowed by default (json.dumps writes it)
    with pytest.raises(sl.UnsafeDocumentError, match="non-finite number Infinity"):
        sl.json_loads("[Infinity]", allow_nan=False)
    with pytest.raises(ValueError, match="is not JSON"):
        sl.json_loads("{", "x")


def _npz(path, **arrays):
    np.savez(path, **arrays)
    return path


def test_zip_members_are_bounded_by_their_declared_sizes(tmp_path):
    p = tmp_path / "z.zip"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("data", b"\0" * 5000)
    with pytest.raises(sl.UnsafeDocumentError, match=r"member 'data' inflates to 5000 bytes"):
        sl.check_zip(p, "SB3 zip", 4000)
    assert set(sl.check_zip(p, "SB3 zip", 5000)) == {"data"}
    with zipfile.ZipFile(p) as zf:
        with pytest.raises(sl.UnsafeDocumentError, match="inflates to 5000 bytes"):
            sl.read_zip_member(zf, "data", "x", 4999)
        assert sl.read_zip_member(zf, "data", "x", 5000) == b"\0" * 5000


def test_npy_headers_read_shapes_without_data_and_refuse_lies_and_objects(tmp_path):
    p = _npz(tmp_path / "a.npz", t=np.arange(4.0), m=np.array("{}"))
    heads = sl.npy_headers(p, "episode file")
    assert heads["t"] == ((4,), np.dtype("<f8")) and heads["m"][0] == ()
    liar = tmp_path / "liar.npz"
    buf = io.BytesIO()
    npformat.write_array_header_1_0(buf, {"descr": "<f8", "fortran_order": False, "shape": (10**9,)})
    with zipfile.ZipFile(liar, "w") as zf:
        zf.writestr("t.npy", buf.getvalue() + b"\0" * 64)
    with pytest.raises(sl.UnsafeDocumentError, match=r"'t' declares shape \(1000000000,\) float64"):
        sl.npy_headers(liar, "plan file")
    obj = tmp_path / "obj.npz"
    np.savez(obj, x=np.array([{"a": 1}], dtype=object), allow_pickle=True)
    with pytest.raises(sl.UnsafeDocumentError, match="holds pickled objects"):
        sl.npy_headers(obj, "plan file")
    junk = tmp_path / "junk.npz"
    with zipfile.ZipFile(junk, "w") as zf:
        zf.writestr("readme.txt", "hi")
    with pytest.raises(sl.UnsafeDocumentError, match="is not a .npy array"):
        sl.npy_headers(junk, "episode file")


def test_csv_lines_longer_than_the_limit_are_refused_with_their_line(tmp_path, monkeypatch):
    monkeypatch.setattr(target_csv, "_SCAN_CHUNK", 7)  # lines across many chunk boundaries
    cases = [(b"t,v,omega\n0,1,0\n", None), (b"t,v,omega\n0,1,0\n" + b"1" * 41 + b"\n", 3), (b"t,v,omega\n" + b"1" * 40 + b"\n", None),
             (b"\n\n\n" + b"x" * 60, 4), (b"x" * 41, 1), (b"x" * 40, None), (b"12\n" * 9 + b"y" * 50 + b"\n1\n", 10)]
    for text, line in cases:
        p = tmp_path / "x.csv"
        p.write_bytes(text)
        if line is None:
            target_csv.check_line_lengths(p, 40)
        else:
            with pytest.raises(ValueError, match=rf"line {line} is longer than the allowed 40 bytes"):
                target_csv.check_line_lengths(p, 40)


def test_a_csv_row_with_millions_of_commas_is_refused_not_accepted(tmp_path):
    p = tmp_path / "commas.csv"
    p.write_bytes(b"t,v,omega\n0,1,0" + b"," * 2_000_000 + b"\n0.1,1,0\n")
    with pytest.raises(ValueError, match="line 2 is longer than the allowed 1048576 bytes"):
        target_csv.load_columns(p)
