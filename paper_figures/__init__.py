"""The studies' scripts: the Pendulum-v1 and Hopper-v5 answers, the exact bridge and the exact nature's runs.

Thin command lines over the installed library (``tcmdp.deep.report.answer``, ``tcmdp.deep.sweep.archive``,
``tcmdp.bridge``), run from a checkout as ``python -m paper_figures.NAME``; a study of one's own can copy them.
Not part of the installed ``tcmdp`` package.
"""
