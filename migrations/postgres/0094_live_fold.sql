-- The live filter's journal (as in SQLite's 0094): `live_filter.state` is a checkpoint
-- rewritten every few dozen folded cycles; each upload appends the cycle and the observation
-- the filter stepped on here. A motor's filter is its checkpoint with the entries after the
-- checkpoint's last_cycle replayed in cycle order. Writing a checkpoint deletes the entries it
-- covers.
create table live_fold
(
    motor_id bigint not null references motor (motor_id) on delete cascade,
    cycle    bigint not null,
    entry    bytea  not null,
    primary key (motor_id, cycle)
);
