"""The versioned schema of the bsel results store (DuckDB).

Only :class:`bsel.store.ResultsStore` executes this SQL. The column tuples below are the single source of
truth for what a caller may pass: :meth:`~bsel.store.ResultsStore.finish_run` rejects unknown keys and columns
instead of dropping them silently.

Conventions
-----------
- Timestamps of the store's own bookkeeping (``created_at``, ``finished_at``) are UTC, stored as naive
  ``TIMESTAMP``. Simulation timestamps (``timeseries.timestamp``) are the building's local standard time, the
  start of the 15-minute step, exactly as in the log format (:mod:`bsel.logs.schema`).
- Energies are kWh (per run for KPIs and zone results, per step in the time series), temperatures degC,
  discomfort K*h, floor area m2, ``sim_seconds`` the wall-clock seconds the simulation took.
- ``timeseries`` has no primary key on purpose: a year of 15-minute steps for 15 zones is half a million rows
  per run, and an ART index on them would cost memory and insert time for no query we make (reads filter on
  ``run_id``, which DuckDB's zone maps serve because a run's rows are inserted together).

- ``ground_truth.policy_digest`` is the content digest of the policy's weights
  (:attr:`bsel.policies.PolicyLibrary.policy_digests`). Policy ids name training runs and survive retraining,
  so a value belongs to an (id, digest) pair: readers ask for the digests of the library at hand and never see
  values of other weights. Values of several versions of one policy may be kept side by side. ``NULL`` means
  unknown (values written before version 2) and matches no digest.

Migrations
----------
:data:`SCHEMA_VERSION` is the version this code writes. ``MIGRATIONS[v]`` is a list of statements that take a
version-``v`` store to version ``v + 1``; when the store opens an older file it applies every step up to
:data:`SCHEMA_VERSION` in one transaction, so a file is either fully migrated or untouched. The statements are
frozen text: a later version changes the tables with a new step, never by editing an old one.

- 1 -> 2: ``ground_truth`` gains ``policy_digest`` and the digest joins its key. DuckDB cannot change a primary
  key in place, so the table is rebuilt (copied, dropped, renamed); the copied values get ``NULL`` digests.
  A key column that may be ``NULL`` cannot be in a primary key, so the key is a ``UNIQUE`` constraint (``NULL``
  digests never conflict; the store writes none).
- 2 -> 3: HVAC energy is every HVAC end use in every carrier, plant included (:mod:`bsel.energy`). ``run_kpis``
  gains the carrier groups and end uses (``district_heating_kwh`` ... ``heat_recovery_kwh``,
  ``discomfort_total_kh``) and ``energy_accounting``: 2 for runs recorded with end-use meters, ``NULL`` for older
  runs, whose ``total_kwh`` was the ``Electricity:HVAC`` + ``NaturalGas:HVAC`` meters only (no plant, no boiler)
  and must not be compared with newer ones. ``zone_results`` gains ``hvac_kwh`` (the zone's share of the
  building's HVAC energy) and ``reheat_carrier``. ``ground_truth.reward`` may name any objective.
- 3 -> 4: ``timeseries`` gains ``hvac_kwh``, the zone's share of the building's HVAC energy in the step (kWh), so
  that the shares of a step add up to the building's metered HVAC energy of that step (``NULL`` for older runs).
- 4 -> 5: ``run_kpis`` and ``zone_results`` gain ``ventilation_short_h`` (occupied zone-hours with less outdoor
  air than the zone requires) and ``ventilation_worst_shortfall`` (:mod:`bsel.sim.ventilation`; ``NULL`` for
  older runs and where the model states no requirement).
"""

from __future__ import annotations

SCHEMA_VERSION = 5

RUN_STATUSES = ("running", "done", "failed")
GT_PROTOCOLS = ("one-zone", "all-zones")
#: Objectives a ground-truth value may be stored for (:data:`bsel.objective.OBJECTIVES`, frozen here as text).
GT_REWARDS = ("site", "source", "cost", "carbon", "heating", "heating+cooling")
#: ``run_kpis.energy_accounting`` of runs this code writes (see the 2 -> 3 migration).
ENERGY_ACCOUNTING = 2

#: KPI names accepted by ``finish_run(kpis=...)``, in table order (METHOD.md section 8). All DOUBLE.
KPI_COLUMNS = (
    "hvac_electricity_kwh",
    "gas_kwh",
    "total_kwh",
    "hvac_electricity_kwh_m2",
    "gas_kwh_m2",
    "total_kwh_m2",
    "discomfort_kh",
    "hours_outside_1k",
    "reheat_kwh",
    "cooling_kwh",
    "fan_kwh",
    "floor_area_m2",
    "sim_seconds",
    "district_heating_kwh",
    "district_cooling_kwh",
    "other_fuels_kwh",
    "heating_kwh",
    "pumps_kwh",
    "heat_rejection_kwh",
    "humidification_kwh",
    "heat_recovery_kwh",
    "discomfort_total_kh",
    "energy_accounting",
    "ventilation_short_h",
    "ventilation_worst_shortfall",
)

#: Columns of a zone-results frame: name -> SQL type. ``zone`` is required, the rest may be absent (NULL).
ZONE_RESULT_COLUMNS = {
    "zone": "VARCHAR",
    "policy_id": "VARCHAR",  # NULL when the zone ran the default controller
    "reheat_kwh": "DOUBLE",
    "cooling_kwh": "DOUBLE",  # the zone's air loop, as in reward 3.2
    "discomfort_kh": "DOUBLE",
    "hours_outside_1k": "DOUBLE",
    "mean_action": "DOUBLE",  # mean minimum air-flow fraction while the air loop ran
    "hvac_kwh": "DOUBLE",  # the zone's share of the building's HVAC energy (bsel.sim.attribution)
    "reheat_carrier": "VARCHAR",  # what pays for the reheat: a carrier, or the plant for hot-water coils
    "ventilation_short_h": "DOUBLE",  # occupied hours with less outdoor air than required (bsel.sim.ventilation)
    "ventilation_worst_shortfall": "DOUBLE",  # the worst 1 - delivered / required
}
ZONE_RESULT_REQUIRED = ("zone",)

#: Columns of a time-series frame: name -> SQL type. ``timestamp`` and ``zone`` are required.
TIMESERIES_COLUMNS = {
    "timestamp": "TIMESTAMP",
    "zone": "VARCHAR",
    "action": "DOUBLE",
    "zone_temp_c": "DOUBLE",
    "reheat_kwh": "DOUBLE",
    "cooling_kwh": "DOUBLE",  # the zone's air loop
    "fan_kwh": "DOUBLE",  # the zone's air loop
    "heating_setpoint_c": "DOUBLE",
    "cooling_setpoint_c": "DOUBLE",
    "occupied": "BOOLEAN",
    "hvac_on": "BOOLEAN",
    "hvac_kwh": "DOUBLE",  # the zone's share of the building's HVAC energy in the step (bsel.sim.attribution)
}
TIMESERIES_REQUIRED = ("timestamp", "zone")

#: Columns of a ground-truth frame: name -> SQL type. All but ``run_id`` are required.
GROUND_TRUTH_COLUMNS = {
    "building": "VARCHAR",
    "period_start": "VARCHAR",
    "days": "INTEGER",
    "protocol": "VARCHAR",
    "reward": "VARCHAR",
    "policy_id": "VARCHAR",
    "policy_digest": "VARCHAR",  # content digest of the policy's weights (PolicyLibrary.policy_digests)
    "zone": "VARCHAR",
    "value": "DOUBLE",
    "run_id": "VARCHAR",
}
#: The unique key of a ground-truth value.
GROUND_TRUTH_KEY = ("building", "period_start", "days", "protocol", "reward", "policy_id", "policy_digest", "zone")

_statuses = ", ".join(f"'{s}'" for s in RUN_STATUSES)
_protocols = ", ".join(f"'{s}'" for s in GT_PROTOCOLS)
_rewards = ", ".join(f"'{s}'" for s in GT_REWARDS)

#: Statements that create a version-``SCHEMA_VERSION`` store from an empty file.
CREATE_STATEMENTS: tuple[str, ...] = (
    """
    CREATE TABLE schema_version (
        version    INTEGER PRIMARY KEY,
        applied_at TIMESTAMP NOT NULL
    )
    """,
    f"""
    CREATE TABLE runs (
        run_id       VARCHAR PRIMARY KEY,
        kind         VARCHAR NOT NULL,   -- 'validation' | 'ground_truth' | 'rotation' | 'seasonality' | ...
        building     VARCHAR NOT NULL,
        label        VARCHAR,
        controller   VARCHAR NOT NULL,   -- 'default' | 'selected' | 'policy:<id>' | ...
        config_json  VARCHAR NOT NULL,
        status       VARCHAR NOT NULL CHECK (status IN ({_statuses})),
        error        VARCHAR,
        pid          INTEGER,
        pid_start    BIGINT,             -- process start (Linux clock ticks since boot): tells a reused pid
        host         VARCHAR,
        created_at   TIMESTAMP NOT NULL, -- UTC
        finished_at  TIMESTAMP,          -- UTC
        code_version VARCHAR,
        group_id     VARCHAR             -- ties the default and selected runs of one validation together
    )
    """,
    f"""
    CREATE TABLE run_kpis (
        run_id VARCHAR PRIMARY KEY,
        {", ".join(f"{c} DOUBLE" for c in KPI_COLUMNS)}
    )
    """,
    f"""
    CREATE TABLE zone_results (
        run_id VARCHAR NOT NULL,
        {
        ", ".join(
            f'"{c}" {t}' + (" NOT NULL" if c in ZONE_RESULT_REQUIRED else "") for c, t in ZONE_RESULT_COLUMNS.items()
        )
    },
        PRIMARY KEY (run_id, zone)
    )
    """,
    f"""
    CREATE TABLE timeseries (
        run_id VARCHAR NOT NULL,
        {
        ", ".join(
            f'"{c}" {t}' + (" NOT NULL" if c in TIMESERIES_REQUIRED else "") for c, t in TIMESERIES_COLUMNS.items()
        )
    }
    )
    """,
    f"""
    CREATE TABLE ground_truth (
        building     VARCHAR NOT NULL,
        period_start VARCHAR NOT NULL CHECK (regexp_full_match(period_start, '[0-1][0-9]-[0-3][0-9]')),
        days         INTEGER NOT NULL CHECK (days > 0),
        protocol     VARCHAR NOT NULL CHECK (protocol IN ({_protocols})),
        reward       VARCHAR NOT NULL CHECK (reward IN ({_rewards})),
        policy_id     VARCHAR NOT NULL,
        policy_digest VARCHAR,           -- digest of the policy's weights; NULL: unknown (before version 2)
        zone          VARCHAR NOT NULL,
        value         DOUBLE NOT NULL,   -- minus the zone's energy (kWh) over the period, per the reward
        run_id        VARCHAR,           -- the run that produced it (no foreign key: runs may be deleted)
        UNIQUE ({", ".join(GROUND_TRUTH_KEY)})
    )
    """,
    """
    CREATE TABLE selections (
        selection_id VARCHAR PRIMARY KEY,
        building     VARCHAR NOT NULL,
        created_at   TIMESTAMP NOT NULL, -- UTC
        options_json VARCHAR NOT NULL,
        result_json  VARCHAR NOT NULL
    )
    """,
)

#: ``MIGRATIONS[v]``: statements taking a version-``v`` store to version ``v + 1`` (frozen text, see above).
MIGRATIONS: dict[int, tuple[str, ...]] = {
    1: (
        """
        CREATE TABLE ground_truth_v2 (
            building      VARCHAR NOT NULL,
            period_start  VARCHAR NOT NULL CHECK (regexp_full_match(period_start, '[0-1][0-9]-[0-3][0-9]')),
            days          INTEGER NOT NULL CHECK (days > 0),
            protocol      VARCHAR NOT NULL CHECK (protocol IN ('one-zone', 'all-zones')),
            reward        VARCHAR NOT NULL CHECK (reward IN ('heating', 'heating+cooling')),
            policy_id     VARCHAR NOT NULL,
            policy_digest VARCHAR,
            zone          VARCHAR NOT NULL,
            value         DOUBLE NOT NULL,
            run_id        VARCHAR,
            UNIQUE (building, period_start, days, protocol, reward, policy_id, policy_digest, zone)
        )
        """,
        """
        INSERT INTO ground_truth_v2
        SELECT building, period_start, days, protocol, reward, policy_id, CAST(NULL AS VARCHAR), zone, value, run_id
        FROM ground_truth
        """,
        "DROP TABLE ground_truth",
        "ALTER TABLE ground_truth_v2 RENAME TO ground_truth",
    ),
    2: (
        *(
            f"ALTER TABLE run_kpis ADD COLUMN {c} DOUBLE"
            for c in (
                "district_heating_kwh",
                "district_cooling_kwh",
                "other_fuels_kwh",
                "heating_kwh",
                "pumps_kwh",
                "heat_rejection_kwh",
                "humidification_kwh",
                "heat_recovery_kwh",
                "discomfort_total_kh",
                "energy_accounting",
            )
        ),
        'ALTER TABLE zone_results ADD COLUMN "hvac_kwh" DOUBLE',
        'ALTER TABLE zone_results ADD COLUMN "reheat_carrier" VARCHAR',
        """
        CREATE TABLE ground_truth_v3 (
            building      VARCHAR NOT NULL,
            period_start  VARCHAR NOT NULL CHECK (regexp_full_match(period_start, '[0-1][0-9]-[0-3][0-9]')),
            days          INTEGER NOT NULL CHECK (days > 0),
            protocol      VARCHAR NOT NULL CHECK (protocol IN ('one-zone', 'all-zones')),
            reward        VARCHAR NOT NULL
                CHECK (reward IN ('site', 'source', 'cost', 'carbon', 'heating', 'heating+cooling')),
            policy_id     VARCHAR NOT NULL,
            policy_digest VARCHAR,
            zone          VARCHAR NOT NULL,
            value         DOUBLE NOT NULL,
            run_id        VARCHAR,
            UNIQUE (building, period_start, days, protocol, reward, policy_id, policy_digest, zone)
        )
        """,
        "INSERT INTO ground_truth_v3 SELECT * FROM ground_truth",
        "DROP TABLE ground_truth",
        "ALTER TABLE ground_truth_v3 RENAME TO ground_truth",
    ),
    3: ('ALTER TABLE timeseries ADD COLUMN "hvac_kwh" DOUBLE',),
    4: (
        "ALTER TABLE run_kpis ADD COLUMN ventilation_short_h DOUBLE",
        "ALTER TABLE run_kpis ADD COLUMN ventilation_worst_shortfall DOUBLE",
        'ALTER TABLE zone_results ADD COLUMN "ventilation_short_h" DOUBLE',
        'ALTER TABLE zone_results ADD COLUMN "ventilation_worst_shortfall" DOUBLE',
    ),
}
