-- API tokens (issue 7). A token is `mphm_<token_id>_<secret>`: the id finds the row, the
-- secret (32 random bytes, hex) is checked against `hash` = HMAC-SHA256(auth_key, secret) in
-- constant time. Only the hash is stored: the plaintext is printed once, at creation. A fast
-- keyed hash (not a password hash) is enough because the secret has 256 bits of entropy: there
-- is nothing to brute-force, and the key keeps a stolen table from being checked offline.
-- Revoking sets `revoked_at`; rows are kept for the audit trail.
create table token
(
    token_id   integer primary key autoincrement,
    tenant     text not null,
    role       text not null check (role in ('ingest', 'read', 'plan', 'admin')),
    hash       blob not null,
    label      text,
    created_at text not null default (strftime('%Y-%m-%dT%H:%M:%fZ', 'now')),
    revoked_at text
);

-- The server-side HMAC key (one row, 32 random bytes), made by the first process that needs it.
create table auth_key
(
    auth_key_id integer primary key check (auth_key_id = 1),
    key         blob not null
);
