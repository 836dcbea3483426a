"""The small public face of `pifhands`: every name resolves lazily, and is documented."""
from __future__ import annotations

import doctest
import subprocess
import sys

import pifhands


def test_every_public_name_resolves_and_has_a_docstring():
    for name in pifhands.__all__:
        value = getattr(pifhands, name)
        if name != "__version__":
            assert (value.__doc__ or "").strip(), f"pifhands.{name} has no docstring"


def test_import_is_light():
    """`import pifhands` loads neither torch nor the sub-packages (only its lazy-import helper)."""
    code = "import sys, pifhands; print(sorted(m for m in sys.modules if m.startswith(('torch', 'pifhands.'))))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "['pifhands._util', 'pifhands._util.lazy']", out


def test_the_module_examples_run():
    result = doctest.testmod(pifhands, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0 and result.failed == 0


def test_the_command_line_starts_without_torch():
    """Building the parser (every `pifhands ...` call, `--help` included) does not load torch."""
    code = "import sys; from pifhands.cli.main import build_parser; build_parser(); print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
