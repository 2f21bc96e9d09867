"""The micro-VM's command line (hil/vm/cli.py): ``hil vm-run`` and ``python -m hil.vm``."""
from __future__ import annotations

import subprocess
import sys

import pytest

from hil import vm
from hil.vm import cli


def test_cli_rejects_both_scenario_and_command(capsys):
    with pytest.raises(SystemExit) as e:
        vm.main(["--scenario", "x", "--", "true"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err == ("hil vm-run: error: give either --scenario or a command, not both; "
                   "see hil vm-run --help\n")


def test_help_of_python_m_hil_vm_names_that_module():
    out = subprocess.run([sys.executable, "-m", "hil.vm", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert out.startswith("usage: python -m hil.vm ")
    assert cli.build_parser().format_usage().startswith("usage: hil vm-run ")


def test_hil_verb_help_says_hil_vm_run(capsys):
    from hil.__main__ import main as hil_main
    with pytest.raises(SystemExit) as e:
        hil_main(["vm-run", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: hil vm-run ") and "hil.vm" not in out


def test_hil_run_command_uses_socketcan_and_this_python(tmp_path):
    cmd = vm.hil_run_command("upshift_1_2", tmp_path)
    assert cmd[0] == sys.executable and "socketcan" in cmd and "upshift_1_2" in cmd
