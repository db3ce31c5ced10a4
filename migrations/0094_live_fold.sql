-- The live filter's journal. `live_filter.state` is now a checkpoint, rewritten every few
-- dozen folded cycles instead of on every upload: each upload appends one small row here, the
-- cycle and the observation the filter stepped on, instead of rewriting the whole particle
-- cloud (~130 KB for 2,000 particles). A motor's filter is its checkpoint with the entries
-- after the checkpoint's last_cycle replayed in cycle order; the filter's steps are
-- deterministic (each cycle's random numbers come from the seed and the cycle), so that is
-- bit for bit the filter that folded them one by one. Writing a checkpoint deletes the entries
-- it covers.
create table live_fold
(
    motor_id integer not null references motor (motor_id) on delete cascade,
    cycle    integer not null,
    entry    blob    not null,
    primary key (motor_id, cycle)
) without rowid;
