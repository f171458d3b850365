"""What the Snakemake workflow needs from the library, and nothing else imports.

- :mod:`~planecal.pipeline.config`: checks of the configuration file that Snakemake misses;
- :mod:`~planecal.pipeline.jobs`: logging, failure context and progress of the rule scripts;
- :mod:`~planecal.pipeline.rerun_log`: the intermediate results as Rerun recordings.
"""
