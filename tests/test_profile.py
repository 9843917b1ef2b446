"""``--profile``: where an extraction's time went, step by step (timing.py)."""

import re

import pytest

from envydepth_usd import timing
from envydepth_usd.cli import main

STEPS = ("imports", "probe read", "distant sources", "selection", "primitives + VPLs", "reduction",
         "authoring", "waiting for the emissive representation", "finite check", "layer write",
         "waiting for the textures", "other")
#: The steps of the textures' thread, overlapping the steps above.
BESIDE = ("emissive representation", "residual write", "texture write")


def _table(err):
    rows = dict(re.findall(r"^  (\S.*?)\s+(\d+\.\d+) s", err, flags=re.M))
    return {k.strip(): float(v) for k, v in rows.items()}


def test_extract_profile_names_every_step_and_adds_up(tmp_path, capsys):
    from envydepth_usd.resources import sample_dir
    src = sample_dir("room") / "room_256.json"
    assert main(["extract", str(src), "-o", str(tmp_path / "s.usdc"), "-q", "--profile"]) == 0
    out, err = capsys.readouterr()
    assert "VPLs" in out and "profile:" not in out      # the summary stays alone on stdout
    rows = _table(err)
    for name in STEPS:
        assert name in rows, (name, err)
    total = rows.pop("total")
    assert sum(rows.values()) == pytest.approx(total, abs=0.01)
    assert re.search(r"total .* \(\d+\.\dx the selection\)", err)
    beside = err.split("overlapping the steps above:")[1]
    rows = dict(re.findall(r"^    (\S.*?)\s+(\d+\.\d+) s", beside, flags=re.M))
    assert set(rows) == set(BESIDE), err


def test_without_profile_nothing_is_printed(tmp_path, capsys):
    from envydepth_usd.resources import sample_dir
    src = sample_dir("room") / "room_256.json"
    assert main(["extract", str(src), "-o", str(tmp_path / "s.usdc"), "-q"]) == 0
    assert "profile" not in capsys.readouterr().err


def test_steps_exclude_their_nested_steps(monkeypatch):
    clock = iter(range(100))
    monkeypatch.setattr(timing.time, "perf_counter", lambda: float(next(clock)))
    with timing.step("ignored"):          # no collector: nothing timed, no clock read
        pass
    with timing.collect() as prof:
        with timing.step("outer"):        # t = 0 .. 5
            with timing.step("inner"):    # t = 1 .. 2
                pass
            with timing.step("inner"):    # t = 3 .. 4
                pass
    assert prof.seconds == {"inner": 2.0, "outer": 3.0}
    with timing.step("after"):
        pass
    assert "after" not in prof.seconds


def test_a_second_threads_steps_are_kept_beside_the_first_threads(monkeypatch):
    import contextvars
    import threading

    clock = iter(range(100))
    monkeypatch.setattr(timing.time, "perf_counter", lambda: float(next(clock)))

    def second():
        with timing.step("texture write"):      # t = 1 .. 4
            with timing.step("inner"):          # t = 2 .. 3
                pass
    with timing.collect() as prof:
        with timing.step("authoring"):          # t = 0 .. 5, the thread inside it
            t = threading.Thread(target=contextvars.copy_context().run, args=(second,))
            t.start()
            t.join()
    # the second thread's steps neither count as nested in the first's nor
    # add to its sum
    assert prof.seconds == {"authoring": 5.0}
    assert prof.beside == {"inner": 1.0, "texture write": 2.0}
    table = timing.profile_table(prof, {}, 5.0)
    assert "on a second thread, overlapping the steps above:" in table
    assert re.search(r"^    texture write\s+2\.000 s$", table, flags=re.M)


def test_profile_table_reports_other_and_the_ratio():
    prof = timing.Profile()
    prof.add("imports", 0.5)
    prof.add("authoring", 2.0)
    text = timing.profile_table(prof, {"probe": 0.1, "selection": 1.0}, 4.0)
    rows = _table(text)
    assert rows == {"imports": 0.5, "probe read": 0.1, "selection": 1.0, "authoring": 2.0,
                    "other": 0.4, "total": 4.0}
    assert "(4.0x the selection)" in text
