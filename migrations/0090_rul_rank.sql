-- The fleet list's ranking (GET /v1/rul: failed, due, healthy, no prognosis; then the remaining
-- life's lower bound; then the id) computed in SQL, so that a page reads and decodes only its
-- own rows. The status needs three numbers of the summary besides `rul.system_rul_lower` and
-- `rul.current_cycle`: S now, its failure threshold and the median system EOL. They are written
-- with the summary at every RUL write; the rank itself cannot be stored or indexed, because it
-- depends on the motor's last uploaded cycle (the age of the prognosis), which every upload moves.
-- Summaries written before this migration get their numbers here; a row the query finds without
-- them (or without a summary at all) has them read from its documents instead.
alter table rul_summary add column s_current real;
alter table rul_summary add column s_threshold real;
alter table rul_summary add column eol_median integer;

update rul_summary
set s_current   = json_extract(summary, '$.system.current'),
    s_threshold = json_extract(summary, '$.system.threshold'),
    eol_median  = json_extract(summary, '$.system.eol.median');
