"""The Snakemake workarounds (``endodepth.snakemake_workarounds``) against the installed
Snakemake. ``test_the_params_change_bug_is_still_there`` fails once Snakemake fixes or changes
the internal that ``list_only_changed_params`` corrects: remove the workaround then (and this
file). That the command lists only changed outputs is tested end to end in tests/test_faults.py
(``test_list_changes_params_lists_only_changed_outputs``).
"""

import subprocess
import sys
import textwrap


def run_fresh(code: str) -> str:
    """``code`` in a fresh interpreter (no patch applied yet); its stdout."""
    result = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_the_params_change_bug_is_still_there():
    out = run_fresh(
        """
        from endodepth.snakemake_workarounds import empty_params_change_lists_files
        print(empty_params_change_lists_files())
        """
    )
    assert out.split() == ["True"], (
        "snakemake.persistence.ParamsChange no longer behaves as the bug of Snakemake 9.27 "
        "(an empty change iterating files): remove list_only_changed_params"
    )


def test_the_patch_lists_only_real_changes_and_applies_once():
    out = run_fresh(
        """
        from snakemake.persistence import ParamsChange
        from endodepth.snakemake_workarounds import (
            empty_params_change_lists_files, list_only_changed_params)
        print(list_only_changed_params(), list_only_changed_params())
        print(empty_params_change_lists_files())
        empty = ParamsChange() | ParamsChange(files={"a"})
        real = empty | ParamsChange(only_new={"x"}, files={"b"})
        print(list(empty), sorted(real))
        """
    )
    assert out.splitlines() == ["True False", "False", "[] ['b']"]
