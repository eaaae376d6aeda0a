"""Run directories -> tables mirroring the paper's Tables I-X, markdown and figures.

Entry point: `rctad.reports.markdown.write_report(run_dirs, out, include_paper=True)`.
Modules: `runs` (read run / grid / ablation directories), `tables` (Tables I-X as DataFrames; Table I
in `table_planning`), `robustness` (corruption x severity, RR / CE / AUROC), `routing` (RCA routes per
grid condition), `paper` (the paper's reported rows, paper.json), `figures`, `fig_bev`, `fig_cameras`
(PNG figures; `figure_files`: saving one), `render` (markdown tables).
"""
