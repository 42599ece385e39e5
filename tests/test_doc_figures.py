"""Figures the docs quote, against their source: the code's constants, a deterministic run
(train/doc_tables.py), the committed results file (docs/results/leaderboard.json) or the
CHANGELOG. A figure that goes stale fails here."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: the reference docs: what the project is now (the research log and the changelog are history)
REFERENCE_DOCS = [REPO / "README.md",
                  *sorted(p for p in (REPO / "docs").glob("*.md") if p.name != "research-log.md")]
RESULTS = REPO / "docs" / "results" / "leaderboard.json"


def _text(name: str) -> str:
    return (REPO / name).read_text()


def _flat(text: str) -> str:
    """The text with its line breaks as spaces, so a sentence wrapped over lines matches."""
    return re.sub(r"\s+", " ", text)


def _results() -> dict:
    return json.loads(RESULTS.read_text())["results"]


# ---- the reward table ----------------------------------------------------------------------

def test_the_env_reward_table_is_what_the_env_gives():
    """docs/env.md's "Returns of fixed programs", row by row, against `python -m
    train.doc_tables rewards` (each program's seed-0 episode on the env as it is)."""
    from train.doc_tables import REWARD_HEADER, reward_table

    text = _text("docs/env.md")
    at = text.index(REWARD_HEADER.splitlines()[0])
    doc = text[at:].split("\n\n")[0].strip().splitlines()
    want = reward_table().splitlines()
    assert len(doc) == len(want)
    for got, row in zip(doc, want):
        assert got == row


# ---- supervisor and sensor settings ------------------------------------------------------

def _quoted_settings() -> list[tuple[str, str, str]]:
    """(doc, name, value) for each setting of the supervisor or parameter of the sensor model
    that a reference doc quotes with its value: `name` (value ...) in prose, or the default
    column of a parameter table row `| `name` | unit | default |`."""
    from agents.supervisor import SETTINGS
    from envs.sensors import SENSOR_PARAMETERS

    names = set(SETTINGS) | set(SENSOR_PARAMETERS)
    out = []
    for doc in REFERENCE_DOCS:
        text = doc.read_text()
        for name, value in re.findall(r"`(\w+)` \(([-+]?[0-9][0-9.e+-]*)", text):
            if name in names:
                out.append((doc.name, name, value))
        for name, value in re.findall(r"^\| `(\w+)` \| [^|]* \| ([-+]?[0-9][0-9.e+-]*) \|", text,
                                      re.M):
            if name in names:
                out.append((doc.name, name, value))
    return out


def test_the_docs_quote_settings():
    """The scan below finds the supervisor's settings and the sensor model's parameters."""
    from agents.supervisor import SETTINGS
    from envs.sensors import SENSOR_PARAMETERS

    found = {name for _, name, _ in _quoted_settings()}
    assert found >= set(SETTINGS)  # docs/supervisor.md names every setting with its value
    assert found >= set(SENSOR_PARAMETERS)  # docs/parameters.md's table, every parameter


@pytest.mark.parametrize("doc, name, value", _quoted_settings(), ids=lambda v: str(v))
def test_every_quoted_setting_is_the_codes_default(doc, name, value):
    from agents.supervisor import SETTINGS
    from envs.sensors import SENSOR_PARAMETERS

    default = SETTINGS[name][0] if name in SETTINGS else SENSOR_PARAMETERS[name].default
    assert float(value) == pytest.approx(default), f"{doc}: `{name}` quoted as {value}, code {default}"


def test_the_no_echo_margin_is_the_supervisors():
    """docs/supervisor.md's no-echo row gives the speed margin above the radar's minimum that
    agents/supervisor.py states for `echo_samples`."""
    from agents.supervisor import SETTINGS

    code = re.search(r"minimum speed by ([0-9.]+) m/s", SETTINGS["echo_samples"][2]).group(1)
    row = next(ln for ln in _text("docs/supervisor.md").splitlines() if ln.startswith("| no echo"))
    doc = re.search(r"minimum speed (?:by|\+) ([0-9.]+) m/s", row).group(1)
    assert float(doc) == float(code)


def test_the_env_card_gives_the_sensor_models_white_noise():
    """docs/env.md: "the white noise is 0.02 m/s on the speeds ..., 0.004 m/s² on `decel` and
    8 N m on the torques", and sensor_noise's default behind them."""
    from envs.sensors import SENSOR_PARAMETERS as S

    text = _flat(_text("docs/env.md"))
    m = re.search(r"the white noise is ([0-9.]+) m/s on the speeds \(([0-9.]+) % of 3 m/s\), "
                  r"([0-9.]+) m/s² on `decel` and ([0-9.]+) N m on the torques", text)
    assert m, "docs/env.md no longer states the default white noise"
    speed, share, accel, torque = map(float, m.groups())
    assert speed == S["wheel_noise_m_s"].default == S["radar_noise_m_s"].default
    assert share == pytest.approx(round(100 * speed / 3.0, 1))
    assert accel == S["accel_noise_m_s2"].default
    assert torque == S["torque_noise_nm"].default
    # sensor_noise in scaled units: x 5 m/s, x 1 m/s², x 2000 N m
    m = re.search(r"the defaults are ([0-9.]+)'s: ([0-9.]+) m/s, ([0-9.]+) m/s², ([0-9.]+) N m", text)
    noise, v, a, t = map(float, m.groups())
    assert (noise * 5, noise * 1, noise * 2000) == pytest.approx((v, a, t))
    assert (v, a, t) == (speed, accel, torque)


# ---- the energy balance --------------------------------------------------------------------

ENERGY_DOCS = {  # doc -> the phrase that precedes the fast kernel's figure
    "docs/model.md": "|dE - W| / |W|, is ",
    "docs/parameters.md": "energy balance |dE - W| / |W| ",
    "docs/validation.md": "| 1 % (tests/test_physics.py, tests/test_load_transfer.py, "
                          "tests/test_rail_sections.py) | ",
}


def test_the_energy_balance_the_docs_give_is_the_kernels():
    """The three docs give the fast kernel's energy balance over the physics tests' runs as
    `python -m train.doc_tables energy` prints it, each saying what it measures."""
    from train.doc_tables import energy_range

    want = energy_range()
    for doc, phrase in ENERGY_DOCS.items():
        text = _flat(_text(doc))
        assert phrase + want in text, f"{doc}: the energy balance is not given as {want}"
        at = text.index(phrase + want)
        # what it measures is said next to it: the balance of energy and work, on which runs
        near = text[max(0, at - 400): at + 200].replace("\\|", "|")
        assert "|dE - W| / |W|" in near and ("runs" in near or "stage" in near), doc
    model = _flat(_text("docs/model.md"))
    assert "2e-4 (stage 1) to 9e-4 (on a curve)" in model
    lo, hi = want.split(" to ")
    assert lo == "2e-4" and hi == "9e-4"


@pytest.mark.slow
def test_the_reference_energy_balance_the_docs_give():
    from train.doc_tables import energy_range

    want = energy_range("reference", ("paper-stage1", "paper-stage2"))
    assert f"{want} on the reference (stages 1 and 2)" in _flat(_text("docs/model.md"))
    assert f"{want} (reference, stages 1 and 2)" in _flat(_text("docs/validation.md"))


# ---- figures from the committed results ---------------------------------------------------

def test_the_speed_page_gives_the_shipped_seeds_figures():
    """docs/speed.md's shipped seed 0 and the seeds' spread, against docs/results/leaderboard.json."""
    res = _results()["all"]
    seeds = [res[f"learned-seed{k}"] for k in range(3)]
    text = _flat(_text("docs/speed.md"))
    s0 = seeds[0]
    assert (f"the shipped seed 0 stops {100 * s0['feasible_success_rate']:.1f} % of the feasible "
            f"cases at {100 * s0['paired_stop_ratio']:+.1f} % with {s0['feasible_lockups']} lock-ups"
            ) in text
    rates = [100 * s["feasible_success_rate"] for s in seeds]
    stops = [100 * s["paired_stop_ratio"] for s in seeds]
    locks = [s["feasible_lockups"] for s in seeds]
    assert (f"the three shipped seeds {min(rates):.1f}-{max(rates):.1f} % at {min(stops):+.1f} to "
            f"{max(stops):+.1f} % with {min(locks)} to {max(locks)} lock-ups") in text


def test_the_oracle_pairs_more_cases_where_the_benchmark_page_says():
    """docs/benchmark.md lists the suites where the oracle pairs more cases than are feasible,
    with both counts, as the committed results have them."""
    res = _results()
    text = _flat(_text("docs/benchmark.md"))
    para = text[text.index("**Why the oracle can pair more cases than are feasible.**"):]
    para = para[:para.index("## ")]
    quoted = {s: (int(f), int(p)) for s, f, p in
              re.findall(r"`([\w-]+)` \((\d+)(?: feasible cases, the oracle|,) (\d+)", para)}
    want = {s: (v["oracle"]["feasible_cases"], v["oracle"]["paired_cases"])
            for s, v in res.items() if v["oracle"]["paired_cases"] > v["oracle"]["feasible_cases"]}
    assert quoted == want


def test_the_readme_fault_figures_are_the_committed_results():
    """README: on `faults` the supervised controllers stop LO-HI % of the feasible cases, the
    bare ones LO-HI %, keeping LO-HI % of their fault-free twins' stops; the supervisor
    isolates N of N dead or stuck sensors within 0.5 s, with false alarms on LO-HI of M
    fault-free cases; the patch suite's lock-ups supervised and bare."""
    res = _results()
    faults = res["faults"]
    supervised = [p for p in ("slip", "learned-seed0", "learned-seed1", "learned-seed2")]
    bare = ["slip-bare", "learned-seed0-bare"]
    sup = [100 * faults[p]["feasible_success_rate"] for p in supervised]
    bar = [100 * faults[p]["feasible_success_rate"] for p in bare]
    kept = [100 * faults[p]["stops_kept_rate"] for p in supervised]
    text = _flat(_text("README.md"))
    assert (f"the supervised ones stop {min(sup):.1f}-{max(sup):.1f} % of the feasible cases, "
            f"{min(bar):.0f}-{max(bar):.0f} % bare, and keep {min(kept):.0f}-{max(kept):.0f} % "
            "of the stops the same trains make without the fault") in text
    alls = res["all"]
    for p in supervised:
        assert alls[p]["critical_detected"] == alls[p]["critical_faults"]
    alarms = [alls[p]["false_alarm_cases"] for p in supervised]
    n = alls["slip"]["critical_faults"]
    free = alls["slip"]["fault_free_cases"]
    assert (f"within 0.5 s ({n} of {n}), with false alarms on {min(alarms)}-{max(alarms)} of "
            f"{free} fault-free cases") in text
    locks = [res["patch"][p]["feasible_lockups"] for p in supervised]
    locks_bare = sorted({res["patch"][p]["feasible_lockups"] for p in bare})
    bare_text = "-".join(map(str, (locks_bare[0], locks_bare[-1]) if len(locks_bare) > 1
                             else locks_bare))
    assert (f"(`patch`: {min(locks)}-{max(locks)} of its {res['patch']['oracle']['feasible_cases']}"
            f" feasible cases supervised, {bare_text} bare)") in text


# ---- the env's version history against the CHANGELOG ---------------------------------------

#: what each version of the env says it brought, and the CHANGELOG section (release) that must
#: say it too: version -> {release: [(a phrase of docs/env.md's entry, one of the CHANGELOG's)]}
VERSION_CLAIMS = {
    "v2": {"Unreleased": [("odometry", "odometry"),
                          ("`slope_error_permille`", "slope_error_permille"),
                          ("`mass_error`", "mass_error"),
                          ("`actuator_faults`", "actuator_faults"),
                          ("`scale`", "kind `scale`"),
                          ("groups of channels", "groups of channels"),
                          ("`DeprecatedEnv`", "DeprecatedEnv")]},
    "v1": {"0.3.0": [("sensor model", "sensor model"),
                     ("sensor faults", "Sensor faults"),
                     ("5 ms", "5 ms physics step"),
                     ("`sensor_randomization`", "sensor_randomization"),
                     ("`fault_randomization`", "fault_randomization")]},
    "v0": {"0.2.0": [("6 000 N m/s", "fast release"),
                     ("solves each wheel's creep force implicitly", "creep force implicitly"),
                     ("load transfer", "load transfer"),
                     ("`thrust_angle_deg`", "thrust angle"),
                     ("`rail_sections`", "rail sections"),
                     ("`speed_sensor_bias`", "speed-sensor bias"),
                     ("past the adhesion peak", "adhesion peak")],
           "0.1.0": [("initial version", "MineTrainBraking-v0")]},
}
#: the release a CHANGELOG section ships as (the [Unreleased] section is the coming one)
RELEASES_OF = {"Unreleased": "0.4.0"}


def _changelog_sections() -> dict[str, str]:
    text = _text("CHANGELOG.md")
    parts = re.split(r"^## \[([^\]]+)\].*$", text, flags=re.M)
    return {parts[i]: _flat(parts[i + 1]) for i in range(1, len(parts), 2)}


def _version_history() -> dict[str, str]:
    text = _text("docs/env.md")
    hist = text[text.index("## Version History"):]
    return {m.group(1): _flat(m.group(2))
            for m in re.finditer(r"^\* (v\d+)\b(.*?)(?=^\* v\d|\Z)", hist, re.M | re.S)}


def test_each_version_history_entry_matches_the_changelog():
    """Each entry of docs/env.md's Version History names the minebrake releases it covers, and
    what it says each brought is in that release's CHANGELOG section, not in another version's."""
    from envs.registration import ENV_ID

    history, changelog = _version_history(), _changelog_sections()
    assert list(history) == [f"v{k}" for k in range(int(ENV_ID.rsplit("-v", 1)[1]), -1, -1)]
    assert set(history) == set(VERSION_CLAIMS)
    for version, by_release in VERSION_CLAIMS.items():
        entry = history[version]
        for release, claims in by_release.items():
            assert release in changelog, f"CHANGELOG has no section [{release}]"
            assert RELEASES_OF.get(release, release) in entry.split(":")[0], \
                f"{version} does not name minebrake {RELEASES_OF.get(release, release)}"
            for doc_phrase, changelog_phrase in claims:
                assert doc_phrase in entry, f"{version}: {doc_phrase!r} missing"
                assert changelog_phrase.lower() in changelog[release].lower(), \
                    f"CHANGELOG [{release}] does not say {changelog_phrase!r}"
    # a version claims no change that an earlier version's release brought
    versions = list(VERSION_CLAIMS)  # newest first
    for i, version in enumerate(versions):
        own = {p for claims in VERSION_CLAIMS[version].values() for p, _ in claims}
        for older in versions[i + 1:]:
            for claims in VERSION_CLAIMS[older].values():
                for doc_phrase, _ in claims:
                    if doc_phrase not in own:
                        assert doc_phrase not in history[version], \
                            f"{version} claims {doc_phrase!r}, a change of {older}"


def test_the_changelog_names_each_release_and_the_unreleased_version():
    """The CHANGELOG's header names the commit of every release it lists, and the [Unreleased]
    section is the version pyproject.toml and CITATION.cff give."""
    text = _text("CHANGELOG.md")
    releases = re.findall(r"^## \[(\d+\.\d+\.\d+)\] - \d{4}-\d{2}-\d{2}$", text, re.M)
    assert releases[:3] == ["0.3.0", "0.2.0", "0.1.0"]
    head = _flat(text[:text.index("## [")])
    for release in releases:
        assert re.search(rf"{re.escape(release)} is [0-9a-f]{{7}}", head), release
    coming = RELEASES_OF["Unreleased"]
    assert re.search(rf'^version = "{re.escape(coming)}\.dev\d+"$', _text("pyproject.toml"), re.M)
    assert re.search(rf"^version: {re.escape(coming)}\.dev\d+$", _text("CITATION.cff"), re.M)
    assert f"{coming}.dev" in _changelog_sections()["Unreleased"]


def test_the_env_docstring_history_names_the_same_releases():
    import envs.mine_train_env as m

    doc = m.MineTrainBrakingEnv.__doc__
    hist = doc[doc.index("## Version History"):]
    assert "v2 (minebrake 0.4.0)" in hist
    assert "v1 (minebrake 0.3.0)" in hist and "v0 (minebrake 0.1.0 and 0.2.0)" in hist
    v2 = hist[:hist.index("* v1")]
    assert "odometry" in v2 and "actuator_faults" in v2 and "5 ms" not in v2
    v1 = hist[hist.index("* v1"):hist.index("* v0")]
    assert "load transfer" not in v1 and "creep" not in v1 and "release" not in v1
