"""hil: the bench that starts the plant and the TCU on a bus, records it and reports.

Scripting (docs/hil.md, "Scripting"): ``hil.run(scenario, **options)`` is
``hil.runner.run(hil.runner.RunOptions(scenario=scenario, **options))``; it returns a
``RunResult`` whose ``report`` is a ``hil.results.Report`` (report.json, typed views).
"""


def run(scenario=None, **options):
    """One run, as ``hil run`` makes it; ``options`` are the fields of
    ``hil.runner.RunOptions`` (vehicle, calibration, strategy, transport, realtime, out,
    port, quiet, echo_timeout_s, dbc ...)."""
    from hil.runner import RunOptions, run as run_options
    return run_options(RunOptions(scenario=scenario, **options))
