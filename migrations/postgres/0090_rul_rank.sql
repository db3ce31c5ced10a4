-- The fleet list's ranking computed in SQL (as migrations/0090_rul_rank.sql in SQLite): the
-- numbers of each motor's latest prognosis the rank needs, in a narrow table written with `rul`
-- and `rul_summary` in the same transaction; rows written before it get theirs here.
create table rul_rank
(
    motor_id      bigint primary key references motor (motor_id) on delete cascade,
    current_cycle bigint           not null,
    lower         double precision not null,
    s_current     double precision not null,
    s_threshold   double precision not null,
    eol_median    bigint
);

insert into rul_rank (motor_id, current_cycle, lower, s_current, s_threshold, eol_median)
select motor_id, current_cycle, lower, s_current, s_threshold, eol_median
from (select r.motor_id,
             r.current_cycle,
             r.system_rul_lower                                                                as lower,
             (coalesce(s.summary, r.result)::jsonb #>> '{system,current}')::double precision   as s_current,
             (coalesce(s.summary, r.result)::jsonb #>> '{system,threshold}')::double precision as s_threshold,
             (coalesce(s.summary, r.result)::jsonb #>> '{system,eol,median}')::bigint          as eol_median
      from rul r
               left join rul_summary s on s.motor_id = r.motor_id) d
where s_current is not null
  and s_threshold is not null;
