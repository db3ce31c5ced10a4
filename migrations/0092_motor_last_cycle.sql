-- Each motor's last uploaded cycle on its own row, kept by a trigger on every cycle insert (in
-- the inserting transaction, so it can never lag behind a committed cycle). The fleet list
-- ranks every motor by the age of its prognosis (last cycle less the prognosis cycle) on each
-- page; reading one column of the motor row replaces a `max(cycle)` index seek per motor.
-- Cycles are never deleted on their own (only with their motor), so the value only grows.
alter table motor add column last_cycle integer;

update motor
set last_cycle = (select max(cycle) from cycle c where c.motor_id = motor.motor_id);

-- The ranking scans a tenant's motors (optionally one fleet, without the retired) reading only
-- these columns: a covering index, so that it does not read the wide motor rows (their
-- documents) unless a label filter needs the labels.
create index motor_rank_idx on motor (tenant, motor_id, fleet_id, retired_at, last_cycle);

create trigger cycle_last_cycle
    after insert
    on cycle
begin
    update motor
    set last_cycle = max(coalesce(last_cycle, -1), new.cycle)
    where motor_id = new.motor_id;
end;
