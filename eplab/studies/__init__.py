"""The paper's studies, by the name a recipe gives in its `study` field."""

from eplab.studies import (
    chaos_map,
    continuation,
    deps_fit,
    energy_drift,
    error_vs_time,
    poincare_section,
    precession,
    work_precision,
)

STUDIES = {s.name: s for s in (error_vs_time.STUDY, energy_drift.STUDY, poincare_section.STUDY, deps_fit.STUDY,
                               work_precision.STUDY, chaos_map.STUDY, continuation.STUDY,
                               precession.STUDY)}


def report_table(summary: dict) -> str | None:
    """The study's own table of a run's summary (deps-fit's fit, work-precision's runs, ...), or
    None for a study whose results are a row per method."""
    table = STUDIES[summary["study"]].table
    return None if table is None else table(summary)
