"""Fuzzing the readers: no document and no stage, however mangled, may raise
anything but the project's InputError (exit 2 from the CLI, never exit 1).

Seeded, so a failure names a case that can be replayed: the annotation
documents bundled with the project are mutated (fields deleted, values of
the wrong type, extreme and non-finite numbers, deep nesting, huge strings,
layers duplicated or shuffled) and fed to the loader in-process; a small
stage written once from a tiny synthetic probe is truncated and hand-edited
and read by the code of ``info``, ``export-vpls`` and ``preview``.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import random
import re
from pathlib import Path

import pytest

from envydepth_usd.annotations import load_annotations, parse_annotations
from envydepth_usd.errors import InputError

REPO_ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = sorted([*REPO_ROOT.glob("sample_stages/*/*.json"),
                    *REPO_ROOT.glob("benchmarks/annotations/*.json")])

ODD_VALUES = [None, True, False, 0, -1, 1, 1.5, -0.0, "", "x", " ", [], {}, [1, 2],
              [[0.5, 0.5]], {"a": 1}, {"type": []}, ["include"], 1e-320, 1e-300, 1e308,
              -1e308, math.nan, math.inf, -math.inf, 10 ** 400, -(10 ** 30), 2 ** 63,
              "\ud800", "x" * 100000, "distant", "horizontal_plane", "include", 0.999999,
              1e-8, 20.0, 1e5, 100000]


def _paths(node, prefix=()):
    """Every path into a JSON tree (dict keys and list indices), to a depth
    of 12."""
    yield prefix
    if len(prefix) >= 12:
        return
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node[:12]):          # the first points of long strokes
            yield from _paths(v, prefix + (i,))


def _get(node, path):
    for k in path:
        node = node[k]
    return node


def _nested(depth, leaf):
    for _ in range(depth):
        leaf = [leaf]
    return leaf


def mutate(doc, rng: random.Random):
    """One to three random edits of a copy of ``doc``."""
    doc = copy.deepcopy(doc)
    for _ in range(rng.randint(1, 3)):
        paths = list(_paths(doc))
        path = rng.choice(paths)
        op = rng.choice(["delete", "odd", "odd", "number", "nest", "string", "dup", "shuffle",
                         "wrap", "extra"])
        if not path:
            if op == "delete":
                return rng.choice([[], "x", 1, None, {}])
            continue
        parent, key = _get(doc, path[:-1]), path[-1]
        value = parent[key]
        if op == "delete":
            del parent[key]
        elif op == "odd":
            parent[key] = rng.choice(ODD_VALUES)
        elif op == "number":
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                parent[key] = rng.choice([value * 10.0 ** rng.randint(-300, 300), -value,
                                          value + 1e-12, int(value) if math.isfinite(value)
                                          else 0, 0, math.nan])
            else:
                parent[key] = rng.choice([1e30, -1e30, 1e-30, 10 ** 5000])
        elif op == "nest":
            parent[key] = _nested(rng.choice([2, 50, 300]), value)
        elif op == "string":
            parent[key] = rng.choice(["x" * 10 ** 6, "\x00", "é" * 300, "../../etc/passwd",
                                      (value * 3 if isinstance(value, str) else "xyz")])
        elif op == "dup" and isinstance(parent, list):
            parent.insert(key, copy.deepcopy(value))
        elif op == "shuffle" and isinstance(value, list):
            rng.shuffle(value)
        elif op == "wrap":
            parent[key] = rng.choice([[value], {"value": value}])
        elif op == "extra" and isinstance(value, dict):
            value[rng.choice(["extra", "", "type", "name", "x" * 1000])] = rng.choice(ODD_VALUES)
    return doc


@pytest.fixture(scope="module")
def documents():
    assert DOCUMENTS, "no bundled annotation documents found"
    return [json.loads(p.read_text(encoding="utf-8")) for p in DOCUMENTS]


def test_bundled_documents_are_valid(documents):
    for p, doc in zip(DOCUMENTS, documents):
        parse_annotations(doc, source=p)


def test_mutated_documents_give_input_errors_only(documents):
    rng = random.Random(20)
    counts = {"valid": 0, "refused": 0}
    for case in range(3000):
        doc = mutate(rng.choice(documents), rng)
        try:
            ann = parse_annotations(doc, source=Path("fuzz.json"))
        except InputError as e:
            counts["refused"] += 1
            assert len(str(e)) < 600, (case, str(e)[:700])
            continue
        except Exception as e:        # noqa: BLE001 - what the fuzzer hunts
            pytest.fail(f"case {case}: {type(e).__name__}: {str(e)[:300]}")
        counts["valid"] += 1
        # a valid document saves and reloads to the same document
        again = parse_annotations(json.loads(ann.to_json()), source=Path("fuzz.json"))
        assert again.to_dict() == ann.to_dict(), case
    assert counts["valid"] > 100 and counts["refused"] > 1000, counts


def test_mutated_document_files_give_input_errors_only(documents, tmp_path):
    # Through the file reader: JSON text edits (truncations, junk) as well.
    rng = random.Random(21)
    path = tmp_path / "fuzz.json"
    for case in range(400):
        doc = mutate(rng.choice(documents), rng)
        try:
            text = json.dumps(doc)
        except (ValueError, RecursionError):      # not serialisable (lone surrogate, depth)
            continue
        edit = rng.random()
        if edit < 0.2:
            text = text[: rng.randrange(len(text) + 1)]
        elif edit < 0.3:
            i = rng.randrange(len(text) + 1)
            text = text[:i] + rng.choice(["}", "]", ",", "\"", "\\", "NaN", "-", "1e999",
                                          "[" * 100000]) + text[i:]
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            load_annotations(path)
        except InputError:
            pass
        except Exception as e:        # noqa: BLE001
            pytest.fail(f"case {case}: {type(e).__name__}: {str(e)[:300]}")


# --------------------------------------------------------------------------
# stages

@pytest.fixture(scope="module")
def small_stage(tmp_path_factory):
    """A folder with probe.exr, ann.json and s.usda (a 16x32 box room, 8 lights)."""
    from envydepth_usd.imagefile import write_exr
    from envydepth_usd.synthetic import box_room, room_annotation

    d = tmp_path_factory.mktemp("stage")
    room = box_room()
    write_exr(d / "probe.exr", room.render(16, 32)[0])
    doc = room_annotation(room, probe="probe.exr", window_distance=3.0)
    doc["layers"] = [l for l in doc["layers"] if l["name"] in ("floor", "ceiling")]
    (d / "ann.json").write_text(json.dumps(doc))
    rc, _, err = _main(["-q", "extract", str(d / "ann.json"), "-o", str(d / "s.usda"),
                        "--lights", "8"])
    assert rc == 0, err
    return d


def _main(argv):
    from envydepth_usd.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, out.getvalue(), err.getvalue()


def _edit_stage(text: str, rng: random.Random, documents) -> str:
    """One hand edit of a .usda text."""
    op = rng.choice(["truncate", "number", "number", "delete-line", "type", "variant",
                     "annotation", "array", "junk", "format"])
    lines = text.split("\n")
    if op == "truncate":
        return text[: rng.randrange(len(text))]
    if op == "number":
        nums = list(re.finditer(r"(?<![\w.])-?\d+\.?\d*(?:e[-+]?\d+)?", text))
        m = rng.choice(nums)
        new = rng.choice(["nan", "inf", "-inf", "1e39", "-1e39", "0", "-1", "1e-45",
                          "99999999999", "3.5"])
        return text[:m.start()] + new + text[m.end():]
    if op == "delete-line":
        i = rng.randrange(len(lines))
        return "\n".join(lines[:i] + lines[i + 1:])
    if op == "type":
        for a, b in rng.sample([("def Points", "def Mesh"), ("def DomeLight", "def Xform"),
                                ("def Mesh", "def Points"), ("float3[]", "float[]"),
                                ("color3f[]", "float[]"), ("int2[]", "int[]"),
                                ("normal3f[]", "float3"), ("def Xform \"EnvyDepth\"",
                                                           "def Scope \"EnvyDepth\""),
                                ("asset inputs:texture:file", "string inputs:texture:file")], 3):
            if a in text:
                return text.replace(a, b, 1)
        return text
    if op == "variant":
        return re.sub(r'(string lightRepresentation = )"\w+"', r'\1"bogus"', text, count=1)
    if op == "annotation":
        # USD writes the document single-quoted, escaping ' and \\
        m = re.search(r"string \"envydepth:annotations\" = '((?:[^'\\\\]|\\\\.)*)'", text)
        if m is None:               # an earlier edit cut it
            return text
        doc = mutate(rng.choice(documents), rng)
        try:
            enc = json.dumps(doc).replace("\\", "\\\\").replace("'", "\\'")
        except (ValueError, RecursionError):
            return text
        return text[:m.start(1)] + enc + text[m.end(1):]
    if op == "array":            # drop elements of an array: lengths disagree
        m = rng.choice(list(re.finditer(r"\[\(([^\]]*)\)\]", text)) or [None])
        if m is None:
            return text
        items = m.group(1).split("), (")
        keep = items[: rng.randrange(len(items))]
        return text[:m.start()] + "[(" + "), (".join(keep) + ")]" + text[m.end():]
    if op == "format":
        return re.sub(r'int "envydepth:format" = \d+', rng.choice(
            ['int "envydepth:format" = 3', 'string "envydepth:format" = "1"',
             'double "envydepth:format" = 1.5']), text, count=1)
    i = rng.randrange(len(text))
    return text[:i] + rng.choice(["{", "}", "(", ")", "\"", "@", "\x00", "[", "]"]) + text[i:]


def _commands(stage: Path, out: Path):
    return [["info", str(stage)],
            ["export-vpls", str(stage), "-o", str(out / "v.txt")],
            ["export-vpls", str(stage), "-o", str(out / "v.txt"), "--lights", "3"],
            ["preview", str(stage), "-o", str(out / "p.png"), "--width", "16",
             "--height", "16"]]


def test_hand_edited_stages_give_input_errors_only(small_stage, documents, tmp_path):
    import shutil

    rng = random.Random(22)
    original = (small_stage / "s.usda").read_text(encoding="utf-8")
    assert _edit_stage(original, random.Random(0), documents) != original
    assert "string \"envydepth:annotations\" = '{" in original     # the form edited
    for f in small_stage.iterdir():
        if f.name != "s.usda":
            shutil.copy(f, tmp_path / f.name)
    stage = tmp_path / "s.usda"
    seen = {0: 0, 2: 0}
    for case in range(200):
        text = original
        for _ in range(rng.randint(1, 2)):
            text = _edit_stage(text, rng, documents)
        stage.write_text(text, encoding="utf-8")
        argv = _commands(stage, tmp_path)[case % 4]
        rc, out, err = _main(argv)
        assert rc in (0, 2), f"case {case} ({argv[0]}): exit {rc}\n{err[-2000:]}"
        assert "Traceback" not in err, (case, err[-2000:])
        if rc == 0 and argv[0] == "export-vpls":
            assert not re.search(r"\b(nan|inf)\b", (tmp_path / "v.txt").read_text(),
                                 re.IGNORECASE), case
        seen[rc] += 1
    assert seen[0] and seen[2], seen


def test_truncated_crate_stages(small_stage, tmp_path):
    # Truncations only: random bytes flipped inside a crate file can crash
    # usd-core's crate reader itself (a segmentation fault in
    # Usd.Stage.Open), which no Python code can turn into a message.
    from envydepth_usd.usd import read_stage

    rng = random.Random(23)
    crate = tmp_path / "c.usdc"
    rc, _, err = _main(["-q", "extract", str(small_stage / "ann.json"), "-o", str(crate),
                        "--lights", "8"])
    assert rc == 0, err
    data = crate.read_bytes()
    read_stage(crate)
    bad = tmp_path / "bad.usdc"
    for case in range(120):
        bad.write_bytes(data[: rng.randrange(len(data))])
        argv = _commands(bad, tmp_path)[case % 4]
        rc, _, err = _main(argv)
        assert rc in (0, 2), f"case {case} ({argv[0]}): exit {rc}\n{err[-2000:]}"
