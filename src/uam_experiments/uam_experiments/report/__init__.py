"""The sections of the reproduction report, one module per section of the paper's results
(assembled by ``uam_experiments.paper_report.build_report``).
"""
