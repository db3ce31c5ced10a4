-- What the fleet views read of each motor's latest prognosis (the app's PrognosisSummary), a
-- small document written with `rul` in the same transaction and under the same never-backwards
-- rule, so that a fleet query neither reads nor parses every motor's full prognosis document.
-- Kept as a table of its own as in SQLite (migrations/0085_rul_summary.sql). Prognoses written
-- before it have no row here; the fleet query then falls back to the full document.
create table rul_summary
(
    motor_id      bigint primary key references motor (motor_id) on delete cascade,
    current_cycle bigint not null,
    summary       text   not null
);
