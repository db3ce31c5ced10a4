-- The fleet list's ranking (GET /v1/rul: failed, due, healthy, no prognosis; then the remaining
-- life's lower bound; then the id) computed in SQL, so that a page reads and decodes only its
-- own rows. The status needs, besides the motor's last cycle (0092), five numbers of its latest
-- prognosis: the cycle it was computed at, the system RUL's lower bound, S now, its failure
-- threshold and the median system EOL. They get a narrow table of their own, written with
-- `rul` and `rul_summary` in the same transaction under the same never-backwards rule: the
-- ranking reads every motor's row, and a wide row (a document beside the numbers) would make it
-- read a page per motor. The rank itself cannot be stored or indexed: it depends on the last
-- uploaded cycle (the age of the prognosis), which every upload moves.
--
-- Prognoses written before this table get their row here, from their documents; a motor the
-- query finds with `rul` but no row here has them read from its documents instead.
create table rul_rank
(
    motor_id      integer primary key references motor (motor_id) on delete cascade,
    current_cycle integer not null,
    lower         real    not null,
    s_current     real    not null,
    s_threshold   real    not null,
    eol_median    integer
);

insert into rul_rank (motor_id, current_cycle, lower, s_current, s_threshold, eol_median)
select motor_id, current_cycle, lower, s_current, s_threshold, eol_median
from (select r.motor_id,
             r.current_cycle,
             r.system_rul_lower                                                 as lower,
             json_extract(coalesce(s.summary, r.result), '$.system.current')    as s_current,
             json_extract(coalesce(s.summary, r.result), '$.system.threshold')  as s_threshold,
             json_extract(coalesce(s.summary, r.result), '$.system.eol.median') as eol_median
      from rul r
               left join rul_summary s on s.motor_id = r.motor_id)
where s_current is not null
  and s_threshold is not null;
