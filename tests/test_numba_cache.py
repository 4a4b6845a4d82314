"""The numba cache policy (``pzdrig.numba_cache``): a cached caller sees its callees' edits.

Each case runs the kernels in fresh processes (the on-disk cache is what is tested), edits a callee's
file between runs, and checks the value the cached caller returns. Plain ``njit(cache=True)`` returns
the old value in the edited runs (numba keys a function on its own file only).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(cwd: Path, script: str) -> dict:
    """Run ``script`` in a fresh interpreter with ``cwd`` first on sys.path; its last stdout line is JSON."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(cwd), str(ROOT)])}
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(textwrap.dedent(text))


CALLER = """
    import json
    from demo.caller import f
    print(json.dumps({"value": f(3.0), "hits": sum(f.stats.cache_hits.values()),
                      "misses": sum(f.stats.cache_misses.values())}))
    """


@pytest.fixture
def demo(tmp_path: Path) -> Path:
    """demo.caller.f (cached) calls demo.mid.h (by name) and demo.leaf.g (through the module), and h
    calls demo.leaf.g: f(3) = g(3) + h(3) with g(x) = SCALE * x, h(x) = g(x) + 1."""
    _write(tmp_path / "demo/__init__.py", "")
    _write(tmp_path / "demo/leaf.py", """
        from pzdrig.numba_cache import cached_njit

        SCALE = 2.0


        @cached_njit
        def g(x):
            return SCALE * x
        """)
    _write(tmp_path / "demo/mid.py", """
        from demo.leaf import g
        from pzdrig.numba_cache import cached_njit


        @cached_njit
        def h(x):
            return g(x) + 1.0
        """)
    _write(tmp_path / "demo/caller.py", """
        import demo.leaf
        from demo.mid import h
        from pzdrig.numba_cache import cached_njit


        @cached_njit
        def f(x):
            return demo.leaf.g(x) + h(x)
        """)
    return tmp_path


def _edit(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))


def test_an_edited_callee_two_modules_away_recompiles_the_cached_caller(demo):
    first = _run(demo, CALLER)
    assert first == {"value": 13.0, "hits": 0, "misses": 1}
    assert _run(demo, CALLER) == {"value": 13.0, "hits": 1, "misses": 0}  # unchanged: loaded from the cache

    _edit(demo / "demo/leaf.py", "return SCALE * x", "return SCALE * x + 100.0")  # a function body
    assert _run(demo, CALLER) == {"value": 213.0, "hits": 0, "misses": 1}
    assert _run(demo, CALLER) == {"value": 213.0, "hits": 1, "misses": 0}

    _edit(demo / "demo/leaf.py", "SCALE = 2.0", "SCALE = 5.0")  # a constant numba froze into the code
    assert _run(demo, CALLER)["value"] == 5.0 * 3 + 100 + 5.0 * 3 + 100 + 1

    _edit(demo / "demo/mid.py", "return g(x) + 1.0", "return g(x) + 2.0")  # the middle module
    assert _run(demo, CALLER)["value"] == 5.0 * 3 + 100 + 5.0 * 3 + 100 + 2


def test_an_unrelated_file_leaves_the_cache_in_use(demo):
    _run(demo, CALLER)
    _write(demo / "demo/other.py", "X = 1\n")
    (demo / "demo/__init__.py").write_text("# the package\n")
    assert _run(demo, CALLER) == {"value": 13.0, "hits": 1, "misses": 0}


def test_cached_njit_refuses_a_cache_option():
    from pzdrig.numba_cache import cached_njit

    with pytest.raises(TypeError, match="cache="):
        cached_njit(cache=False)


PLANT = """
    import json
    import pzdrig.rig.sim.plant
    from pzdrig.rig.sim.plant import Plant, run_steps

    assert pzdrig.rig.sim.plant.__file__.startswith({root!r}), pzdrig.rig.sim.plant.__file__
    p = Plant()
    with p.lock:
        p.set_sampling(1000.0)
        p.set_enabled(True)
        p.set_amplifier(100.0, 1e4)
        p.start_sine(0.01, 2.0, 0.0, 3, 0.05)
        s = p.advance_to(0.2)
    print(json.dumps({{"last": s[-1].tolist(), "hits": sum(run_steps.stats.cache_hits.values())}}))
    """


def test_the_rig_plant_sees_an_edit_of_the_damper_physics(tmp_path):
    """The project's own layout: ``rig.sim.plant.run_steps`` (cached) calls ``damper_step`` in
    rig/sim/damper.py. A copy of those files gets a damper whose returned force is 1 kN higher
    (its state, which the actuator reads, unchanged): the plant's recorded force moves by 1 kN."""
    sim = tmp_path / "pzdrig/rig/sim"  # the installed layout: rig/ is pzdrig.rig
    sim.mkdir(parents=True)
    for name in ("piezo", "damper", "amplifier_model", "actuator", "plant"):
        shutil.copy(ROOT / f"rig/sim/{name}.py", sim / f"{name}.py")
    for name in ("__init__", "numba_cache"):
        shutil.copy(ROOT / f"pzdrig/{name}.py", tmp_path / f"pzdrig/{name}.py")
    (tmp_path / "pzdrig/rig/__init__.py").write_text("")
    (sim / "__init__.py").write_text("")
    script = PLANT.format(root=str(tmp_path))
    before = _run(tmp_path, script)
    assert _run(tmp_path, script) == {**before, "hits": 1}

    damper = sim / "damper.py"
    assert damper.read_text().count("    ds[DS_E] += power * dt\n    return force\n") == 1
    _edit(damper, "    ds[DS_E] += power * dt\n    return force\n", "    ds[DS_E] += power * dt\n    return force + 1000.0\n")
    after = _run(tmp_path, script)
    assert after["hits"] == 0
    t, x, v, f, temperature, volt = after["last"][:6]  # SR_T … SR_VOLT (SR_CURR, SR_XREF follow)
    assert [t, x, v, temperature, volt] == [before["last"][i] for i in (0, 1, 2, 4, 5)]
    assert f == pytest.approx(before["last"][3] + 1000.0, abs=1e-6)



def test_a_file_cached_under_another_module_name_is_compiled_anew(tmp_path):
    """The same files imported under another module name (pzdrig's folders were once installed as
    ``identify``, now as ``pzdrig.identify``, from the same files): code cached under the old name refers
    to that module, so the new name must miss the cache and compile, not load it and fail to import."""
    _write(tmp_path / "rel/__init__.py", "")
    _write(tmp_path / "rel/leaf.py", """
        from pzdrig.numba_cache import cached_njit


        @cached_njit
        def g(x):
            return 2.0 * x
        """)
    _write(tmp_path / "rel/caller.py", """
        from pzdrig.numba_cache import cached_njit

        from .leaf import g


        @cached_njit
        def f(x):
            return g(x) + 1.0
        """)
    outer = tmp_path / "ns/outer"  # ``outer.rel`` is the same folder; plain ``rel`` is not importable from ns/
    _write(outer / "__init__.py", f"__path__ = [{str(tmp_path)!r}]\n")
    def script(name: str) -> str:
        return CALLER.replace("from demo.caller import f", f"from {name}.caller import f")

    assert _run(tmp_path, script("rel")) == {"value": 7.0, "hits": 0, "misses": 1}
    assert _run(tmp_path / "ns", script("outer.rel")) == {"value": 7.0, "hits": 0, "misses": 1}
    assert _run(tmp_path / "ns", script("outer.rel")) == {"value": 7.0, "hits": 1, "misses": 0}
