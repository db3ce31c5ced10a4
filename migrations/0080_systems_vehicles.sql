-- Systems of motors and quadcopter vehicles (issue 9).
--
-- A system groups motors of one tenant under a failure criterion on their performance
-- (`criterion`: the core's SystemCriterion as JSON: series, sum_below {requirement}, k_of_n {k}).
-- Its RUL is computed on request from the members' latest posteriors, so nothing about it goes
-- stale; only the definition is stored. A motor may belong to several systems; a member row
-- keeps the order in which the members were given (their names in reports are "motor <id>").
create table system
(
    system_id  integer primary key autoincrement,
    tenant     text not null,
    name       text not null,
    criterion  text not null,
    created_at text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

create index system_tenant_idx on system (tenant, system_id);

create table system_member
(
    system_id integer not null references system (system_id) on delete cascade,
    position  integer not null check (position >= 0),
    motor_id  integer not null references motor (motor_id) on delete restrict,
    primary key (system_id, position)
) without rowid;

-- A quadcopter (`spec`: the validated VEHICLE.json document, core::vehicle::VehicleSpec).
create table vehicle
(
    vehicle_id integer primary key autoincrement,
    tenant     text not null,
    name       text not null,
    spec       text not null,
    created_at text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now'))
);

create index vehicle_tenant_idx on vehicle (tenant, vehicle_id);

-- One hover flight (a cycle of the vehicle): its raw log as one BLOB of little-endian f64,
-- channel-major (altitude, roll, pitch, yaw, the four rates, then v1..v4: 12 × samples values),
-- exact and byte-comparable like a motor cycle's channels, and the per-flight estimate
-- (core::vehicle::FlightEstimate as JSON: forces, rotor speeds, frictions, max thrusts).
create table vehicle_flight
(
    vehicle_id integer not null references vehicle (vehicle_id) on delete cascade,
    flight     integer not null check (flight >= 0),
    dt         real    not null check (dt > 0),
    samples    integer not null check (samples > 0),
    log        blob    not null,
    estimate   text    not null,
    created_at text    not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    primary key (vehicle_id, flight)
) without rowid;

-- The per-rotor part of a flight's estimate, one row per rotor, like a motor's estimates:
-- friction (mean, std) from the rotor's EKF and its max thrust at the max voltage (eq 21).
create table rotor_estimate
(
    vehicle_id    integer not null,
    flight        integer not null,
    rotor         integer not null check (rotor between 1 and 4),
    friction_mean real    not null,
    friction_std  real    not null,
    max_thrust    real    not null,
    primary key (vehicle_id, rotor, flight),
    foreign key (vehicle_id, flight) references vehicle_flight (vehicle_id, flight) on delete cascade
) without rowid;

-- A vehicle prognosis job (naive Bayes FPT + eq-23 RPF per rotor, the vehicle from the four
-- rotors together). Same life cycle as a motor's job: queued, running, then succeeded / failed;
-- rows left `running` by a stopped process go back to `queued` at the next start. `params` holds
-- the options with the seed fixed, so a rerun gives the same result.
create table vehicle_job
(
    vehicle_job_id integer primary key autoincrement,
    vehicle_id     integer not null references vehicle (vehicle_id) on delete cascade,
    status         text    not null default 'queued'
        check (status in ('queued', 'running', 'succeeded', 'failed')),
    params         text    not null,
    result         text,
    error          text,
    attempts       integer not null default 0,
    created_at     text    not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    finished_at    text
);

create index vehicle_job_vehicle_idx on vehicle_job (vehicle_id, vehicle_job_id);
create index vehicle_job_status_idx on vehicle_job (status, vehicle_job_id);
