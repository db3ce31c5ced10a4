-- The fleet list's order stored on the motor row and indexed, so that a page is an index range
-- scan of its own rows instead of a ranking of every motor (0090 and 0092 said the rank could
-- not be stored because each upload moves it: it can, because each upload already writes the
-- motor row).
--
-- The list's order is (status, remaining, id) with status 0 failed, 1 due, 2 healthy, 3 no
-- prognosis, where due or healthy depends on the query's `due_within`. It does not change the
-- order: a motor is due exactly when its remaining life is at most `due_within`, so among the
-- motors neither failed nor without a prognosis, (status, remaining, id) sorts as (remaining,
-- id). The stored key is therefore `rank_class` (0 failed, 1 due or healthy, 3 no prognosis),
-- `rank_remaining` (the remaining life's lower bound: the system RUL's lower bound less the
-- cycles uploaded since the prognosis; 2^62 beyond the horizon or without one), and the id;
-- the query splits class 1 by its `due_within`.
--
-- The key is a function of the motor's `last_cycle` and its `rul_rank` row (of its `rul`
-- document for a prognosis written before `rul_rank`), kept by the triggers below in the writing
-- transaction. The rule lives once, in the view `motor_risk`.
alter table motor add column rank_class integer not null default 3;
alter table motor add column rank_remaining integer not null default 4611686018427387904;

create view motor_risk as
select motor_id,
       case
           when cc is null then 3
           when s_now < s_thr or eol_med <= coalesce(last_cycle, cc) then 0
           else 1 end as rank_class,
       coalesce(case
                    when cc is null or lower > 4294967295.0 then null
                    else max(cast(lower as integer) - max(coalesce(last_cycle, cc) - cc, 0), 0) end,
                4611686018427387904) as rank_remaining
from (select m.motor_id,
             m.last_cycle,
             case
                 when k.motor_id is not null then k.current_cycle
                 else (select r.current_cycle from rul r where r.motor_id = m.motor_id) end as cc,
             case
                 when k.motor_id is not null then k.lower
                 else (select r.system_rul_lower from rul r where r.motor_id = m.motor_id) end as lower,
             case
                 when k.motor_id is not null then k.s_current
                 else (select json_extract(coalesce(s.summary, r.result), '$.system.current')
                       from rul r
                                left join rul_summary s on s.motor_id = r.motor_id
                       where r.motor_id = m.motor_id) end as s_now,
             case
                 when k.motor_id is not null then k.s_threshold
                 else (select json_extract(coalesce(s.summary, r.result), '$.system.threshold')
                       from rul r
                                left join rul_summary s on s.motor_id = r.motor_id
                       where r.motor_id = m.motor_id) end as s_thr,
             case
                 when k.motor_id is not null then k.eol_median
                 else (select json_extract(coalesce(s.summary, r.result), '$.system.eol.median')
                       from rul r
                                left join rul_summary s on s.motor_id = r.motor_id
                       where r.motor_id = m.motor_id) end as eol_med
      from motor m
               left join rul_rank k on k.motor_id = m.motor_id);

update motor
set (rank_class, rank_remaining) = (select v.rank_class, v.rank_remaining
                                    from motor_risk v
                                    where v.motor_id = motor.motor_id);

-- A page without a fleet filter, and one with: the tenant (and fleet), then the key, covering
-- the filter on retired motors. They replace 0092's scan index.
drop index motor_rank_idx;
create index motor_risk_idx on motor (tenant, rank_class, rank_remaining, motor_id, retired_at);
create index motor_fleet_risk_idx on motor (tenant, fleet_id, rank_class, rank_remaining, motor_id, retired_at);

-- Every upload moves `last_cycle` (0092's trigger), every prognosis writes `rul_rank`. Each
-- trigger evaluates the rule once (UPDATE ... FROM), and a key that did not change (no
-- prognosis, or beyond the horizon) is not written again. SQLite has no trigger on several
-- events, hence one per event with the same body.
create trigger motor_risk_on_last_cycle
    after update of last_cycle
    on motor
begin
    update motor
    set rank_class     = v.rank_class,
        rank_remaining = v.rank_remaining
    from (select rank_class, rank_remaining from motor_risk where motor_id = new.motor_id) as v
    where motor.motor_id = new.motor_id
      and (motor.rank_class, motor.rank_remaining) is not (v.rank_class, v.rank_remaining);
end;

create trigger motor_risk_on_rank_insert
    after insert
    on rul_rank
begin
    update motor
    set rank_class     = v.rank_class,
        rank_remaining = v.rank_remaining
    from (select rank_class, rank_remaining from motor_risk where motor_id = new.motor_id) as v
    where motor.motor_id = new.motor_id
      and (motor.rank_class, motor.rank_remaining) is not (v.rank_class, v.rank_remaining);
end;

create trigger motor_risk_on_rank_update
    after update
    on rul_rank
begin
    update motor
    set rank_class     = v.rank_class,
        rank_remaining = v.rank_remaining
    from (select rank_class, rank_remaining from motor_risk where motor_id = new.motor_id) as v
    where motor.motor_id = new.motor_id
      and (motor.rank_class, motor.rank_remaining) is not (v.rank_class, v.rank_remaining);
end;

create trigger motor_risk_on_rank_delete
    after delete
    on rul_rank
begin
    update motor
    set rank_class     = v.rank_class,
        rank_remaining = v.rank_remaining
    from (select rank_class, rank_remaining from motor_risk where motor_id = old.motor_id) as v
    where motor.motor_id = old.motor_id
      and (motor.rank_class, motor.rank_remaining) is not (v.rank_class, v.rank_remaining);
end;
