-- The fleet list's order stored on the motor row and indexed (as migrations/0093_motor_risk_key.sql
-- in SQLite, which says why the stored key, `rank_class` and `rank_remaining`, sorts as the
-- list's (status, remaining, id) whatever the query's `due_within`).
--
-- The rule lives once, in `motor_risk(motor, last_cycle)`. Not triggers: like `last_cycle`
-- (0092) the key is written by the statements that move its inputs, the upload's `last_cycle`
-- update and the prognosis write (`upsert_rul`), each as its transaction's last lock on the
-- motor row. The function is volatile so that each call reads `rul_rank` as committed when it
-- runs: an upload's update that waited for a concurrent prognosis's motor-row lock recomputes
-- the key from that prognosis, not from its own statement's snapshot.
alter table motor add column rank_class bigint not null default 3;
alter table motor add column rank_remaining bigint not null default 4611686018427387904;

create function motor_risk(p_motor bigint, p_last bigint, out rank_class bigint, out rank_remaining bigint)
    language sql
    volatile
as
$$
select case
           when cc is null then 3
           when s_now < s_thr or eol_med <= coalesce(p_last, cc) then 0
           else 1 end::bigint,
       coalesce(case
                    when cc is null or lower > 4294967295.0 then null
                    else greatest(lower::bigint - greatest(coalesce(p_last, cc) - cc, 0), 0) end,
                4611686018427387904)::bigint
from (select case
                 when k.motor_id is not null then k.current_cycle
                 else (select r.current_cycle from rul r where r.motor_id = p_motor) end as cc,
             case
                 when k.motor_id is not null then k.lower
                 else (select r.system_rul_lower from rul r where r.motor_id = p_motor) end as lower,
             case
                 when k.motor_id is not null then k.s_current
                 else (select (coalesce(s.summary, r.result)::jsonb #>> '{system,current}')::float8
                       from rul r
                                left join rul_summary s on s.motor_id = r.motor_id
                       where r.motor_id = p_motor) end as s_now,
             case
                 when k.motor_id is not null then k.s_threshold
                 else (select (coalesce(s.summary, r.result)::jsonb #>> '{system,threshold}')::float8
                       from rul r
                                left join rul_summary s on s.motor_id = r.motor_id
                       where r.motor_id = p_motor) end as s_thr,
             case
                 when k.motor_id is not null then k.eol_median
                 else (select (coalesce(s.summary, r.result)::jsonb #>> '{system,eol,median}')::bigint
                       from rul r
                                left join rul_summary s on s.motor_id = r.motor_id
                       where r.motor_id = p_motor) end as eol_med
      from (select 1) one
               left join rul_rank k on k.motor_id = p_motor) d
$$;

update motor
set (rank_class, rank_remaining) = (select v.rank_class, v.rank_remaining
                                    from motor_risk(motor.motor_id, motor.last_cycle) v);

-- A page without a fleet filter, and one with: the tenant (and fleet), then the key, covering
-- the filter on retired motors. They replace 0092's scan index.
drop index motor_rank_idx;
create index motor_risk_idx on motor (tenant, rank_class, rank_remaining, motor_id, retired_at);
create index motor_fleet_risk_idx on motor (tenant, fleet_id, rank_class, rank_remaining, motor_id, retired_at);
