-- The cycle table as an ordinary rowid table with its small columns first and the three sample
-- channels last (issue 10: database size, estimate reads, per-motor seeks).
--
-- A row is ~15 KB for a 600-sample cycle. As a WITHOUT ROWID table (since 0001) it was a
-- b-tree of whole rows: SQLite keeps at most ~1/4 of a page of such a row in the tree and the
-- rest in overflow pages whose last one is on average half empty (~2 KB per cycle at 4 KiB
-- pages: 1.18x the raw f64 payload), and even a seek for a motor's last cycle
-- (`max(cycle)`, done per motor by the fleet list) walked interior pages holding few, large
-- cells. As a rowid table the row's overflow pages are full and the `(motor_id, cycle)` key is a
-- compact index of its own, which answers `max(cycle)` and `count(*)` per motor without
-- touching a row. SQLite also reads a column by walking the record from its start: with the
-- estimate after the channels, every estimate read (the estimates list, the history a
-- prognosis or the live filter reads) walked the row's whole overflow chain; now the estimate
-- comes before them.
--
-- Databases created from now on also use 1 KiB pages (`SqliteStore::open`), which shrinks what
-- a row's partly filled pages waste. Existing databases keep their page size (SQLite changes it
-- only with VACUUM: `sqlite3 motor-phm.db 'pragma page_size=1024; vacuum'`, server stopped).
--
-- Nothing references `cycle`, so it is rebuilt inside the migration's transaction.
create table cycle_new
(
    motor_id    integer not null references motor (motor_id) on delete cascade,
    cycle       integer not null check (cycle >= 0),
    dt          real    not null check (dt > 0),
    samples     integer not null check (samples > 0),
    performance real    not null,
    created_at  text    not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    estimate    text    not null,
    voltage     blob    not null,
    current     blob    not null,
    speed       blob    not null,
    primary key (motor_id, cycle)
);

insert into cycle_new (motor_id, cycle, dt, samples, performance, created_at, estimate, voltage, current, speed)
select motor_id, cycle, dt, samples, performance, created_at, estimate, voltage, current, speed
from cycle;

drop table cycle;

alter table cycle_new rename to cycle;
