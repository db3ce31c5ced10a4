-- no-transaction
-- Tenants (issue 7): every fleet and motor belongs to a tenant; jobs, cycles, RUL and live
-- filters belong to their motor's. A token sees only its tenant's rows. Existing rows go to
-- tenant `default`. Fleet ids are client-chosen, so they become unique per tenant: the fleet key
-- is (tenant, fleet_id) and a motor's fleet reference carries its tenant.
--
-- SQLite cannot change a primary key in place: both tables are rebuilt (SQLite's "12-step"
-- procedure). Foreign keys must be off for that, or dropping the old `motor` table would cascade
-- to every cycle and job; that pragma has no effect inside a transaction, hence
-- `no-transaction` above and an explicit transaction below.
pragma foreign_keys = off;

begin;

create table fleet_new
(
    tenant     text not null default 'default',
    fleet_id   text not null,
    labels     text not null default '{}',
    created_at text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    primary key (tenant, fleet_id)
) without rowid;

insert into fleet_new (tenant, fleet_id, labels, created_at)
select 'default', fleet_id, labels, created_at
from fleet;

drop table fleet;
alter table fleet_new rename to fleet;

create table motor_new
(
    motor_id       integer primary key autoincrement,
    tenant         text not null default 'default',
    fleet_id       text,
    name           text not null,
    spec           text not null,
    labels         text not null default '{}',
    auto_prognosis text,
    created_at     text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    retired_at     text,
    foreign key (tenant, fleet_id) references fleet (tenant, fleet_id) on delete restrict
);

insert into motor_new (motor_id, tenant, fleet_id, name, spec, labels, auto_prognosis, created_at, retired_at)
select motor_id, 'default', fleet_id, name, spec, labels, auto_prognosis, created_at, retired_at
from motor;

drop table motor;
alter table motor_new rename to motor;

create index motor_fleet_id_idx on motor (tenant, fleet_id);
create index motor_tenant_idx on motor (tenant, motor_id);

commit;

pragma foreign_keys = on;
