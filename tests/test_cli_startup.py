"""Start-up of the command line: ``jndlab --help`` imports nothing heavy; the help table is each command's own."""

from __future__ import annotations

import subprocess
import sys

from experiments.cli import COMMAND_HELP, build_parser


def test_help_table_matches_each_commands_registered_help():
    parser = build_parser()  # every command registered in full
    sub = next(a for a in parser._actions if a.dest == "command")
    registered = {action.dest: action.help for action in sub._choices_actions}
    assert registered == COMMAND_HELP


def test_help_imports_neither_numpy_nor_any_command():
    code = ("import sys, contextlib, io\n"
            "from experiments.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    try:\n"
            "        main(['--help'])\n"
            "    except SystemExit:\n"
            "        pass\n"
            "heavy = [m for m in ('numpy', 'numba', 'jnd.display', 'experiments.cli.common') if m in sys.modules]\n"
            "print(','.join(heavy))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == ""


def test_a_command_registers_only_itself():
    code = ("import sys\n"
            "from experiments.cli import build_parser\n"
            "build_parser(['mrms', 'a.obj', 'b.obj'])\n"
            "print(sorted(m for m in sys.modules if m.startswith('experiments.cli.')))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "experiments.cli.mrms" in res.stdout and "experiments.cli.profile" not in res.stdout


def test_the_console_entry_returns_mains_status_and_leaves_the_objects_to_the_os(monkeypatch, tmp_path, capsys):
    import gc

    from experiments.cli import console

    missing = tmp_path / "missing.off"
    monkeypatch.setattr(sys, "argv", ["jndlab", "mrms", str(missing), str(missing)])
    assert gc.get_freeze_count() == 0
    try:
        status = console()
        frozen = gc.get_freeze_count()
    finally:
        gc.unfreeze()
    assert status == 2  # main's status for a file that does not exist (experiments/cli/__init__.py)
    assert "missing.off" in capsys.readouterr().err
    assert frozen > 0  # gc.freeze() ran: the exit's collections skip these objects
