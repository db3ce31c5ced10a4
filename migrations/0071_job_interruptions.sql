-- How many times the process died (crash, kill, power cut) while this job was `running`:
-- counted at startup recovery, not by graceful shutdowns. A job that reaches the configured
-- limit (serve --job-max-attempts) fails with the reason instead of being re-queued again.
alter table job add column interruptions integer not null default 0;
