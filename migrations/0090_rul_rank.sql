-- The fleet list's ranking (GET /v1/rul: failed, due, healthy, no prognosis; then the remaining
-- life's lower bound; then the id) computed in SQL, so that a page reads and decodes only its
-- own rows. The status needs three numbers of the summary besides `rul.system_rul_lower` and
-- `rul.current_cycle`: S now, its failure threshold and the median system EOL. They are written
-- with the summary at every RUL write, in columns before the summary document (SQLite reads a
-- record from its start, so a column after a ~1 KB document would mean reading the document).
-- The rank itself cannot be stored or indexed: it depends on the motor's last uploaded cycle
-- (the age of the prognosis), which every upload moves.
--
-- Summaries written before this migration get their numbers here; a row the query finds without
-- them (or without a summary at all) has them read from its documents instead.
create table rul_summary_new
(
    motor_id      integer primary key references motor (motor_id) on delete cascade,
    current_cycle integer not null,
    s_current     real,
    s_threshold   real,
    eol_median    integer,
    summary       text    not null
);

insert into rul_summary_new (motor_id, current_cycle, s_current, s_threshold, eol_median, summary)
select motor_id,
       current_cycle,
       json_extract(summary, '$.system.current'),
       json_extract(summary, '$.system.threshold'),
       json_extract(summary, '$.system.eol.median'),
       summary
from rul_summary;

drop table rul_summary;

alter table rul_summary_new rename to rul_summary;
