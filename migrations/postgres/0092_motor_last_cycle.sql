-- Each motor's last uploaded cycle on its own row (as migrations/0092_motor_last_cycle.sql in
-- SQLite): the fleet list reads it instead of a `max(cycle)` seek per motor. The upload write
-- path keeps it, in the inserting transaction: a one-cycle upload in the INSERT statement
-- itself, a batch with one UPDATE after its inserts. Not a trigger: the trigger's row lock on
-- the motor, taken at the first insert of a batch, deadlocked against a concurrent insert of
-- the same cycle through another replica (which waits for the batch's uncommitted row while
-- the batch waits for the motor). Taken last, the lock cannot be part of such a cycle.
alter table motor add column last_cycle bigint;

update motor
set last_cycle = (select max(cycle) from cycle c where c.motor_id = motor.motor_id);

-- The ranking scans a tenant's motors (optionally one fleet, without the retired) reading only
-- these columns: a covering index, so that it does not read the wide motor rows (their
-- documents) unless a label filter needs the labels.
create index motor_rank_idx on motor (tenant, motor_id, fleet_id, retired_at, last_cycle);
