"""The paper's studies, by the name a recipe gives in its `study` field."""

from eplab.studies import (
    chaos_map,
    continuation,
    deps_fit,
    energy_drift,
    error_vs_time,
    poincare_section,
    work_precision,
)

STUDIES = {s.name: s for s in (error_vs_time.STUDY, energy_drift.STUDY, poincare_section.STUDY, deps_fit.STUDY,
                               work_precision.STUDY, chaos_map.STUDY, continuation.STUDY)}
