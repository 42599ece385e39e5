"""The benchmark: seven suites of distinct held-out cases, every policy one episode per case.

A *case* is a scenario config, the env settings of that case and a reset seed. Suite k
draws its cases from ``default_rng(SeedSequence(entropy=BENCHMARK_ENTROPY, spawn_key=(k,)))``,
a seed space apart from training's small integer seeds; within a suite no two cases are
the same. Suites (docs/benchmark.md): ``random`` (the training distribution),
``adhesion`` (Polach laws outside the four named rails), ``patch`` (a rail section of
another condition along the path), ``sensors`` (sensor noise and a speed-sensor bias),
``no-device`` (no magnetic device), ``faults`` (one fault: a random sensor, common-cause or
actuator fault type, target, start and size) and ``stress`` (the sensor model at the harsh
end of its typical ranges); opt-in, ``fault-sweep`` (a type test) and ``double-faults``.

Per suite and policy: success on the oracle-feasible cases, the stop distance paired
against the oracle's on the cases both stop, mean stop distance, lock-time share and
magnet-on time, with 95 % bootstrap intervals over cases for success and the paired ratio;
the longest run; and for a supervised controller (`agents.supervisor`) the share of the
faults it isolated (dead and stuck ones within 0.5 s) and its false alarms.

The package's modules follow the data: :mod:`.cases` (the suites' draws), :mod:`.running`
(the episodes), :mod:`.metrics` (per suite and policy) and :mod:`.reports` (the files).
"""

from .cases import (
                    ADHESION_RANGES,
                    ALL_SUITES,
                    BENCHMARK_ENTROPY,
                    BENCHMARK_VERSION,
                    DEFAULT_CASES,
                    DEVELOPMENT_ENTROPY,
                    FAULT_FREE_SUITES,
                    FAULT_START_S,
                    FAULT_SUITES,
                    OPT_IN_SUITES,
                    PATCH_LENGTH_M,
                    PATCH_START_M,
                    REFERENCE,
                    SENSOR_NOISE,
                    SPEED_SENSOR_BIAS,
                    STRESS_SHARE,
                    SUITES,
                    SWEEP_TRAINS,
                    Case,
                    check_suites,
                    development_cases,
                    feasible_development_cases,
                    load_cases,
                    make_cases,
                    missing_feature,
                    random_fault,
                    save_cases,
                    stress_sensors,
                    suite_cases,
                    suite_seed_sequence,
                    sweep_cases,
                    with_twins,
)
from .metrics import (
                    BOOTSTRAP_RESAMPLES,
                    BOOTSTRAP_SEED,
                    CI_LEVEL,
                    CRITICAL_FAULTS,
                    DETECTION_S,
                    KEEP_MARGIN_M,
                    TARGET_STOP_VS_ORACLE,
                    TARGET_SUCCESS,
                    _pct,
                    bootstrap_ci,
                    kind_summary,
                    paired_stop_against,
                    read_episodes,
                    suite_metrics,
                    summarize,
                    supervision_metrics,
                    target_misses,
)
from .reports import (
                    CSV_COLUMNS,
                    _ci,
                    _num,
                    episodes_csv,
                    plot_paired,
                    report_markdown,
                    report_meta,
                    supervision_markdown,
                    to_csv,
                    to_markdown,
                    write_reports,
)
from .running import (
                    DEFAULT_POLICIES,
                    PickledPolicy,
                    case_columns,
                    load,
                    pickled,
                    run_benchmark,
                    run_cases,
                    supervision_columns,
                    with_reference,
)

__all__ = [
    "ADHESION_RANGES", "BENCHMARK_ENTROPY", "BENCHMARK_VERSION", "DEFAULT_CASES",
    "DEVELOPMENT_ENTROPY", "FAULT_FREE_SUITES", "FAULT_START_S", "PATCH_LENGTH_M",
    "PATCH_START_M", "REFERENCE", "SENSOR_NOISE", "SPEED_SENSOR_BIAS", "STRESS_SHARE",
    "SUITES", "Case", "check_suites", "development_cases", "feasible_development_cases",
    "make_cases", "missing_feature", "random_fault", "stress_sensors", "suite_seed_sequence",
    "ALL_SUITES", "FAULT_SUITES", "OPT_IN_SUITES", "SWEEP_TRAINS", "load_cases", "save_cases",
    "suite_cases", "sweep_cases", "with_twins", "KEEP_MARGIN_M", "kind_summary",
    "BOOTSTRAP_RESAMPLES", "BOOTSTRAP_SEED", "CI_LEVEL", "CRITICAL_FAULTS", "DETECTION_S",
    "TARGET_STOP_VS_ORACLE", "TARGET_SUCCESS", "_pct", "bootstrap_ci", "paired_stop_against",
    "read_episodes", "suite_metrics", "summarize", "supervision_metrics", "target_misses",
    "CSV_COLUMNS", "_ci", "_num", "episodes_csv", "plot_paired", "report_markdown",
    "report_meta", "supervision_markdown", "to_csv", "to_markdown", "write_reports",
    "DEFAULT_POLICIES", "PickledPolicy", "case_columns", "load", "pickled", "run_cases",
    "run_benchmark", "supervision_columns", "with_reference",
]
