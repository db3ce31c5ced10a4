-- motor-phm schema, version 1.
--
-- Conventions: singular table names, `<table>_id` primary keys (so joins can say
-- `using (motor_id)`), JSON documents stored as TEXT, timestamps as UTC RFC 3339 TEXT
-- (SQLite's strftime, millisecond precision). Foreign keys are enforced (the pool turns them on per
-- connection).

-- A group of motors that is maintained together (a quadcopter's four motors, a satellite's
-- reaction wheels). The id is chosen by the client ("quad-7"); labels are a flat JSON object
-- of string values used to filter fleet dashboards.
create table fleet
(
    fleet_id   text primary key not null,
    labels     text             not null default '{}',
    created_at text             not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

-- One motor, created from the MOTOR.json document (`spec`, validated by the core before it is
-- stored, so every stored spec parses). `auto_prognosis` is NULL unless the motor opted into
-- live RUL: then it holds the options of its incremental particle filter. A retired motor keeps
-- its history but accepts no new cycles or jobs.
create table motor
(
    motor_id       integer primary key autoincrement,
    fleet_id       text references fleet (fleet_id) on delete restrict,
    name           text not null,
    spec           text not null,
    labels         text not null default '{}',
    auto_prognosis text,
    created_at     text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    retired_at     text
);

create index motor_fleet_id_idx on motor (fleet_id);

-- One operating cycle: its raw samples and its health estimate. Each channel is a BLOB of
-- little-endian IEEE-754 f64 (8 bytes per sample, no text round trip): compact, exact,
-- byte-comparable (a re-upload is checked against the stored channels without decoding), and
-- enough to recompute the estimate when the motor's estimator settings change
-- (`update cycle set estimate = …`). The estimate is the EKF's output, the same object the
-- CLI prints (health mean/std per parameter, performance S, covariance), as JSON; it lives in
-- the same row so that storing a new cycle is a single INSERT. The primary key makes a cycle
-- index unique per motor and clusters a motor's cycles in order.
create table cycle
(
    motor_id    integer not null references motor (motor_id) on delete cascade,
    cycle       integer not null check (cycle >= 0),
    dt          real    not null check (dt > 0),
    samples     integer not null check (samples > 0),
    voltage     blob    not null,
    current     blob    not null,
    speed       blob    not null,
    performance real    not null,
    estimate    text    not null,
    created_at  text    not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    primary key (motor_id, cycle)
) without rowid;

-- A durable background job (today: a prognosis fit). The job runner claims queued jobs with
-- one atomic UPDATE ... RETURNING, so two workers can never run the same job; jobs found
-- `running` at startup were interrupted (crash or shutdown) and go back to `queued`.
-- `attempts` counts claims. `params` holds the request with the seed fixed at creation, so
-- a rerun after a restart computes the same result.
create table job
(
    job_id           integer primary key autoincrement,
    motor_id         integer not null references motor (motor_id) on delete cascade,
    kind             text    not null check (kind in ('prognosis')),
    status           text    not null default 'queued'
        check (status in ('queued', 'running', 'succeeded', 'failed', 'cancelled')),
    progress         real    not null default 0 check (progress >= 0 and progress <= 1),
    params           text    not null,
    result           text,
    error            text,
    attempts         integer not null default 0,
    cancel_requested integer not null default 0,
    created_at       text    not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    started_at       text,
    finished_at      text
);

create index job_status_idx on job (status, job_id);
create index job_motor_id_idx on job (motor_id, job_id);

-- The latest prognosis of each motor, from a finished job or from the live particle filter,
-- whichever is newer. `system_rul_lower` is denormalised out of `result` so that the fleet
-- dashboard query (order by the lower bound of the system RUL) is an index scan.
create table rul
(
    motor_id         integer primary key references motor (motor_id) on delete cascade,
    source           text    not null check (source in ('job', 'live')),
    job_id           integer references job (job_id) on delete set null,
    current_cycle    integer not null,
    system_rul_lower real    not null,
    result           text    not null,
    updated_at       text    not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

create index rul_system_rul_lower_idx on rul (system_rul_lower);

-- The persisted state of a motor's incremental particle filter (live RUL): one cheap step
-- per uploaded cycle from this state, never a refit from scratch. `last_cycle` is the last
-- cycle folded in; older (backfilled) cycles are not fed to the filter.
create table live_filter
(
    motor_id   integer primary key references motor (motor_id) on delete cascade,
    last_cycle integer not null,
    state      text    not null,
    updated_at text    not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

-- The posterior samples of a succeeded prognosis job (the degradation fit), kept so that a
-- what-if is answered from exactly the fit the job's report came from, without refitting.
-- JSON (tens of thousands of numbers for 10^4 samples); one row per job, written with the
-- job's result in the same transaction.
create table posterior
(
    job_id    integer primary key references job (job_id) on delete cascade,
    posterior text not null
);
