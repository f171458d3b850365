"""What the Snakemake workflow needs from the library, and nothing else imports.

- :mod:`~planecal.pipeline.config`: checks of the configuration file that Snakemake misses
  (unknown keys, duplicates, NaN), before Snakemake's own validation;
- :mod:`~planecal.pipeline.datasets`: which datasets run and what each one gets (its
  calibration and report, the paper's study when asked for), decided before any job;
- :mod:`~planecal.pipeline.preflight`: what a dry run can check of a dataset's PLUS files and
  of the temporal entries, from the files' headers;
- :mod:`~planecal.pipeline.jobs`: logging, failure context and progress of the rule scripts;
- :mod:`~planecal.pipeline.rerun_log`: the intermediate results as Rerun recordings.
"""
