"""rule_log.log_to: records and the exception that ends a rule script go to the rule's log."""

import subprocess
import sys
import textwrap


def test_an_exception_that_ends_the_script_is_logged_naming_the_job(tmp_path):
    log = tmp_path / "rule.log"
    script = textwrap.dedent(
        f"""
        import logging
        from endodepth.rule_log import log_to
        log_to({str(log)!r}, "smoothing of v1")
        logging.info("started")
        raise ValueError("no points")
        """
    )
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert run.returncode == 1
    assert "ValueError: no points" in run.stderr
    text = log.read_text()
    assert "started" in text and "smoothing of v1 failed" in text
    assert "Traceback" in text and "ValueError: no points" in text
