-- The fleet list's ranking computed in SQL (as migrations/0090_rul_rank.sql in SQLite): S now,
-- its threshold and the median system EOL beside the summary, so that a page of GET /v1/rul
-- reads and decodes only its own rows. The rank depends on the last uploaded cycle, so it is
-- computed per query, not stored.
alter table rul_summary add column s_current double precision;
alter table rul_summary add column s_threshold double precision;
alter table rul_summary add column eol_median bigint;

update rul_summary
set s_current   = (summary::jsonb #>> '{system,current}')::double precision,
    s_threshold = (summary::jsonb #>> '{system,threshold}')::double precision,
    eol_median  = (summary::jsonb #>> '{system,eol,median}')::bigint;
