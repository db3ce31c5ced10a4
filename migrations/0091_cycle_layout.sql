-- The cycle table with its small columns first and the three sample channels last (issue 10,
-- database size and estimate reads). A row is ~15 KB for a 600-sample cycle, so most of it
-- lives in overflow pages, and SQLite reads a column by walking the record from its start:
-- with the estimate after the channels, every estimate read (the estimates list, the history
-- a prognosis or the live filter reads) walked the whole overflow chain of its row. With the
-- estimate before them it is in the row's first page or the next.
--
-- Databases created from now on also use 1 KiB pages (`SqliteStore::open`): a row's last
-- overflow page is on average half empty, which at 4 KiB pages was ~2 KB per 600-sample cycle
-- (1.18x the raw f64 payload); at 1 KiB it is ~0.5 KB. Existing databases keep their page size
-- (SQLite changes it only with VACUUM: `sqlite3 motor-phm.db 'pragma page_size=1024; vacuum'`,
-- with the server stopped).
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
) without rowid;

insert into cycle_new (motor_id, cycle, dt, samples, performance, created_at, estimate, voltage, current, speed)
select motor_id, cycle, dt, samples, performance, created_at, estimate, voltage, current, speed
from cycle;

drop table cycle;

alter table cycle_new rename to cycle;
