"""The checker of tests/layering.py on small made-up source trees: every rule reports what
breaks it, and leaves alone what keeps it."""

from __future__ import annotations

import textwrap
from pathlib import Path

from layering import Violation, check, heavy_modules, load, read_layers

#: Made-up parts, lowest first: `a` and `b` share a layer.
LAYERS = {"errors": 0, "skyroute": 1, "low": 1, "mid": 2, "a": 3, "b": 3, "top": 4}


def tree(tmp_path: Path, files: dict[str, str]) -> Path:
    """`src/skyroute/...` holding `files` (paths under skyroute/, dedented sources)."""
    src = tmp_path / "src"
    files = {"__init__.py": '__all__ = ["__version__"]\n__version__ = "0"\n', **files}
    for name, text in files.items():
        p = src / "skyroute" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(textwrap.dedent(text))
    return src


def found(tmp_path: Path, files: dict[str, str], rule: str | None = None) -> list[str]:
    """`path: what` of every violation (of `rule`), paths under skyroute/."""
    out = check(tree(tmp_path, files), LAYERS)
    return [f"{v.path.removeprefix('src/skyroute/')}: {v.what}" for v in out
            if rule is None or v.rule == rule]


def test_an_import_up_a_layer_is_reported_at_module_and_function_level(tmp_path):
    got = found(tmp_path, {
        "low.py": "import skyroute.top\n",
        "mid.py": "def f():\n    from skyroute.top import g  # lazy: numba\n",
        "top.py": "import numba\nfrom skyroute import low, mid\n\ndef g():\n    pass\n",
    }, "layer")
    assert got == ["low.py: imports skyroute.top: top is above low",
                   "mid.py: imports skyroute.top: top is above mid"]


def test_parts_of_one_layer_are_independent_and_relative_imports_count(tmp_path):
    got = found(tmp_path, {
        "a/__init__.py": "__all__ = []\n",
        "a/x.py": "from ..b import y\nfrom . import z\n",
        "a/z.py": "from skyroute.mid import m\n",
        "b/__init__.py": '__all__ = ["y"]\ny = 1\n',
        "mid.py": "m = 1\n",
    }, "layer")
    assert got == ["a/x.py: imports skyroute.b: b and a are one layer"]


def test_a_part_missing_from_the_table_is_reported(tmp_path):
    assert found(tmp_path, {"stray.py": "x = 1\n"}, "layer") == [
        "stray.py: stray is in no layer (tests/layers.toml)"]


def test_type_checking_imports_count_as_layers_except_in_a_package_init(tmp_path):
    got = found(tmp_path, {
        "low.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                  "    from skyroute.top import T\n",
        "mid/__init__.py": 'from typing import TYPE_CHECKING\n__all__ = ["T"]\n'
                           "if TYPE_CHECKING:\n    from skyroute.top import T\n",
        "top.py": "class T:\n    pass\n",
    }, "layer")
    assert got == ["low.py: imports skyroute.top: top is above low"]


def test_a_lazily_exported_name_is_followed_to_its_module(tmp_path):
    got = found(tmp_path, {
        "mid/__init__.py": 'from typing import TYPE_CHECKING\n__all__ = ["T"]\n'
                           "if TYPE_CHECKING:\n    from skyroute.top import T\n",
        "low.py": "from skyroute.mid import T\n",
        "top.py": "class T:\n    pass\n",
    }, "layer")
    assert got == ["low.py: imports skyroute.top: top is above low"]


def test_private_names_of_another_part_are_reported_however_they_are_reached(tmp_path):
    got = found(tmp_path, {
        "mid/__init__.py": '__all__ = ["_k", "f"]\n',
        "mid/_k.py": "x = 1\n",
        "mid/f.py": "from skyroute.mid import _k\n_y = _k.x\n",  # its own part: fine
        "mid/g.py": "_z = 1\n",
        "top.py": ("import skyroute.mid.g\nimport skyroute.mid._k as k\n"
                   "from skyroute.mid import f\nfrom skyroute.mid.g import _z\n"
                   "a = f._y\nb = skyroute.mid.g._z\nc = skyroute.__version__\n"),
    }, "private")
    assert got == ["top.py: uses skyroute.mid._k, private to mid",
                   "top.py: uses skyroute.mid.g._z, private to mid",
                   "top.py: uses skyroute.mid.f._y, private to mid",
                   "top.py: uses skyroute.mid.g._z, private to mid"]


def test_file_cycles_are_reported_through_function_level_imports_not_type_checking(tmp_path):
    files = {
        "a/__init__.py": "__all__ = []\n",
        "a/x.py": "from skyroute.a import y\n",
        "a/y.py": "def f():\n    from skyroute.a import z\n",
        "a/z.py": "def g():\n    import skyroute.a.x\n",
        "a/p.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                  "    from skyroute.a.q import Q\n",
        "a/q.py": "from skyroute.a.p import P\nQ = 1\n",
    }
    got = check(tree(tmp_path, files), LAYERS)
    cycles = [v for v in got if v.rule == "cycle"]
    assert [v.what for v in cycles] == ["import cycle: skyroute.a.x, skyroute.a.y, skyroute.a.z"]
    assert "skyroute.a.x (line 1) -> skyroute.a.y (line 2) -> skyroute.a.z" in str(cycles[0])


def test_heavy_modules_are_followed_through_module_level_imports_only(tmp_path):
    modules = load(tree(tmp_path, {
        "low.py": "import numba\n",
        "mid.py": "import skyroute.low\n",
        "a/__init__.py": "import cv2\n__all__ = []\n",
        "a/x.py": "def f():\n    import torch\n",
        "top.py": "from skyroute.mid import x\nfrom skyroute.a import x\n",
    }))
    heavy = heavy_modules(modules)
    assert heavy["skyroute.mid"] == {"numba"} and heavy["skyroute.a.x"] == {"cv2"}
    assert heavy["skyroute.top"] == {"numba", "cv2"}


def test_function_level_imports_must_keep_a_named_heavy_module_off_start_up(tmp_path):
    got = found(tmp_path, {
        "low.py": "import json\n",
        "mid.py": "import numba\nimport safetensors\n",
        "top.py": textwrap.dedent("""\
            def ok():
                import torch
                import h11
                import uvicorn
                from safetensors.torch import load_file  # lazy: torch
                from skyroute.mid import x  # lazy: numba
                # lazy: numba
                from skyroute import mid
                from skyroute.mid import y

            def bad():
                import json
                from skyroute.low import x
                from skyroute.mid import y
                from skyroute.mid import z  # lazy: torch
                from safetensors.torch import save_file

                import tqdm
            """),
    }, "lazy")
    assert got == [
        "top.py: lazy import of json loads no heavy module",
        "top.py: lazy import of skyroute.low loads no heavy module",
        "top.py: lazy import of skyroute.mid has no `# lazy: numba` comment",
        "top.py: lazy import of skyroute.mid says lazy: torch, which it does not load",
        "top.py: lazy import of safetensors.torch has no `# lazy: torch` comment",
        "top.py: lazy import of tqdm loads no heavy module",
    ]


def test_packages_list_their_public_names_and_others_use_only_those(tmp_path):
    got = found(tmp_path, {
        "low/__init__.py": "x = 1\n",
        "mid/__init__.py": ('from skyroute.mid.sub import f\n'
                            '__all__ = ["f", "sub", "gone", "f"]\nhidden = 2\n'),
        "mid/sub.py": "def f():\n    pass\n",
        "mid/other.py": "from skyroute.mid import hidden\n",  # its own package: fine
        "top.py": ("from skyroute import mid\nfrom skyroute.mid import f, sub, hidden\n"
                   "a = mid.hidden\nb = mid.sub.f\n"),
    }, "public")
    assert got == ["low/__init__.py: no __all__",
                   "mid/__init__.py: __all__ lists f twice",
                   "mid/__init__.py: __all__ lists gone, which is not there",
                   "top.py: uses skyroute.mid.hidden, not in skyroute.mid.__all__",
                   "top.py: uses skyroute.mid.hidden, not in skyroute.mid.__all__"]


def test_long_files_and_functions_are_reported_numba_kernels_with_a_reason_are_not(tmp_path):
    body = "    x = 1\n" * 100
    got = found(tmp_path, {
        "long.py": "x = 1\n" * 501,
        "low.py": (f"from numba import njit\n\n\ndef plain():\n{body}\n\n@njit\n"
                   f"def bare():\n{body}\n\n# long: one loop, its state in registers\n"
                   f"@njit(cache=True)\ndef kernel():\n{body}\n\n\ndef short():\n"
                   + "    x = 1\n" * 99),
    }, "size")
    assert got == ["long.py: over 500 lines", "low.py: function plain over 100 lines",
                   "low.py: numba kernel bare over 100 lines, no `# long:`"]


def test_a_violation_prints_as_path_line_what_and_its_key_has_no_line():
    v = Violation("src/skyroute/a.py", 12, "size", "over 500 lines", " (612)")
    assert str(v) == "src/skyroute/a.py:12: over 500 lines (612)"
    assert v.key == "src/skyroute/a.py: over 500 lines"


def test_the_layer_table_names_each_part_once(tmp_path):
    (tmp_path / "l.toml").write_text('layers = [["a", "b"], ["c"]]\n')
    assert read_layers(tmp_path / "l.toml") == {"a": 0, "b": 0, "c": 1}
    (tmp_path / "l.toml").write_text('layers = [["a"], ["a"]]\n')
    try:
        read_layers(tmp_path / "l.toml")
    except ValueError as e:
        assert "'a' is in two layers" in str(e)
    else:
        raise AssertionError("a part in two layers was taken")
