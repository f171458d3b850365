"""Rule report: Table 1 (CSV and Markdown) and Figs. 9, 11, 12."""
from planecal.evaluation.options import EvaluationOptions
from planecal.pipeline.jobs import job
from planecal.study.options import ReportOptions
from planecal.study.report import write_study_report
from planecal.study.rows import read_rows

with job(snakemake, "report") as log:
    out = snakemake.output
    write_study_report(read_rows(snakemake.input.trials), read_rows(snakemake.input.points), snakemake.wildcards.dataset,
                       table_csv=out.table_csv, table_md=out.table_md, fig09=out.fig09, fig11=out.fig11, fig12=out.fig12,
                       bands=EvaluationOptions.from_config(snakemake.params.evaluation).bands,
                       options=ReportOptions.from_config(snakemake.params.report), paper=bool(snakemake.params.paper))
    log.info("report for %s written", snakemake.wildcards.dataset)
