"""antcar.jit.compiled: numba's cache where it can be written, and a working kernel where not."""

import json
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("numba")


def test_a_kernel_numba_cannot_cache_still_compiles_and_says_so_once(tmp_path):
    # numba finds no cache folder for a source file that does not exist on disk; that is the
    # refusal a root-owned install run by a user without a home gets, from a cause a test run
    # as root can produce. A real module beside it is cached in its own __pycache__.
    (tmp_path / "on_disk.py").write_text(textwrap.dedent("""
        from antcar.jit import compiled

        @compiled(error_model="numpy")
        def halve(x):
            return x / 2
    """))
    code = textwrap.dedent("""
        import json, logging, sys
        logging.basicConfig(level=logging.WARNING, format="%(name)s %(message)s")
        sys.path.insert(0, sys.argv[1])
        from antcar.jit import compiled
        import on_disk

        source = "def add(a, b):\\n    return a + b\\ndef mul(a, b):\\n    return a * b\\n"
        space = {}
        exec(compile(source, "/nonexistent/kernels.py", "exec"), space)
        add, mul = compiled(space["add"]), compiled(nogil=True)(space["mul"])
        print(json.dumps({"add": add(2, 3), "mul": mul(2.0, 4.0), "halve": on_disk.halve(3.0),
                          "caches": [type(f._cache).__name__ for f in (add, mul, on_disk.halve)],
                          "compiled": [len(f.signatures) for f in (add, mul, on_disk.halve)]}))
    """)
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    assert (result["add"], result["mul"], result["halve"]) == (5, 8.0, 1.5)
    assert result["compiled"] == [1, 1, 1]  # numba compiled each one, not a Python fallback
    assert result["caches"][:2] == ["NullCache", "NullCache"]
    assert result["caches"][2] == "FunctionCache"
    warnings = [line for line in done.stderr.splitlines() if line.startswith("antcar.jit")]
    assert len(warnings) == 1, done.stderr
    assert "cannot cache function 'add'" in warnings[0] and "NUMBA_CACHE_DIR" in warnings[0]
    assert list((tmp_path / "__pycache__").glob("on_disk.halve-*.nbi"))
