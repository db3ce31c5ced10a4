-- What the fleet views (GET /v1/rul, the dashboard's fleet table, /metrics) read of each
-- motor's latest prognosis: a small document (the app's PrognosisSummary: S now and its
-- threshold, system EOL and RUL, health index and EOL per component, the critical component),
-- written with `rul` in the same transaction and under the same never-backwards rule. It is a
-- table of its own, not a column of `rul`: a column after `rul.result` (≈ 10 KB, in overflow
-- pages) would make SQLite walk that document's overflow chain on every row to reach it.
-- Prognoses written before this table have no row here; the fleet query then falls back to the
-- full document, which decodes into the same summary.
create table rul_summary
(
    motor_id      integer primary key references motor (motor_id) on delete cascade,
    current_cycle integer not null,
    summary       text    not null
);
