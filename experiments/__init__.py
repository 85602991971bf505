"""The benchmarks, figures and worked examples: scripts run from the repository root as
``python -m experiments.<script>`` (e.g. ``python -m experiments.bench_startup``); ``common`` and
``fig_common`` hold what they share. Not part of the installed package."""
