"""The analysis package imports cheaply and exports its public names lazily."""

import subprocess
import sys

import coactbench.analysis as analysis


def test_lazy_exports_resolve():
    for name in analysis.__all__:
        assert getattr(analysis, name) is not None
    assert analysis.estimate_tf.__module__ == "coactbench.analysis.sysid"


def test_import_does_not_load_scipy():
    code = "import sys, coactbench.analysis; print('scipy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "False"
