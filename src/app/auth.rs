//! Who may do what: bearer API tokens with roles, and the one rule table both transports apply.
//!
//! A token is `mphm_<token_id>_<secret>` (the secret: 32 random bytes from the OS, hex). The
//! database keeps only HMAC-SHA256(server key, secret) (`migrations/0070_tokens.sql`); a
//! request's secret is checked against it in constant time (`Mac::verify_slice`). A token
//! belongs to one tenant and has one [`Role`]; [`Operation::required_role`] is the rule table
//! (operation → role), and [`Role::grants`] the role hierarchy. REST (`http::auth`) and gRPC
//! (`grpc::auth`) only map their route or method to an [`Operation`] and call
//! [`Authenticator::check`]; its errors are [`AppError::Unauthenticated`] (401 /
//! UNAUTHENTICATED), [`AppError::PermissionDenied`] (403 / PERMISSION_DENIED) and
//! [`AppError::RateLimited`] (429 + Retry-After / RESOURCE_EXHAUSTED), in the one error format.

use super::AppError;
use crate::store::{Store, TokenRow};
use governor::{DefaultKeyedRateLimiter, Quota, RateLimiter, clock::Clock};
use hmac::{KeyInit, Mac};
use std::num::NonZeroU32;
use std::sync::Arc;

type HmacSha256 = hmac::Hmac<sha2::Sha256>;

/// The tenant of rows created before tenants existed, and of `--insecure-no-auth` requests.
pub const DEFAULT_TENANT: &str = "default";

/// The REST header and gRPC metadata key with which an admin token picks a tenant.
pub const TENANT_HEADER: &str = "x-tenant";

/// A token's role. `admin` grants everything, `plan` grants `read`; `ingest` and `read` grant
/// only themselves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Role {
    /// Register motors and fleets, upload cycles.
    Ingest,
    /// Read motors, fleets, estimates, jobs, RUL.
    Read,
    /// Read, plus start and cancel prognoses, what-if and maintenance plans.
    Plan,
    /// Everything, including retiring motors and (from the CLI) token management.
    Admin,
}

impl Role {
    /// Every role.
    pub const ALL: [Role; 4] = [Self::Ingest, Self::Read, Self::Plan, Self::Admin];

    /// The stored / CLI name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Ingest => "ingest",
            Self::Read => "read",
            Self::Plan => "plan",
            Self::Admin => "admin",
        }
    }

    /// Parses a role name.
    ///
    /// # Errors
    /// [`AppError::InvalidInput`] naming the valid roles.
    pub fn parse(s: &str) -> Result<Self, AppError> {
        Self::ALL
            .into_iter()
            .find(|r| r.as_str() == s)
            .ok_or_else(|| AppError::invalid("role", "must be one of ingest, read, plan, admin"))
    }

    /// Whether a token of this role may run an operation that requires `needed`.
    pub fn grants(self, needed: Role) -> bool {
        match self {
            Self::Admin => true,
            Self::Plan => matches!(needed, Self::Plan | Self::Read),
            Self::Read => needed == Self::Read,
            Self::Ingest => needed == Self::Ingest,
        }
    }
}

/// Every operation of the API (REST routes and gRPC methods map onto these).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Operation {
    /// Liveness (`/healthz`, gRPC health): open.
    Health,
    /// List fleets.
    ListFleets,
    /// Read a fleet.
    GetFleet,
    /// Create a fleet or replace its labels.
    PutFleet,
    /// Create a motor.
    CreateMotor,
    /// List motors.
    ListMotors,
    /// Read a motor.
    GetMotor,
    /// Retire a motor.
    RetireMotor,
    /// Upload cycles.
    UploadCycles,
    /// Per-cycle estimates.
    ListEstimates,
    /// Start a prognosis job.
    StartPrognosis,
    /// A motor's jobs.
    ListJobs,
    /// Read or watch a job.
    GetJob,
    /// Cancel a job.
    CancelJob,
    /// A motor's latest RUL.
    GetRul,
    /// RUL ranking (all motors or a fleet's).
    ListRul,
    /// What-if replacement.
    WhatIf,
    /// Fleet maintenance plan.
    PlanMaintenance,
    /// Create, list and revoke tokens (the `token` CLI on the database file).
    ManageTokens,
}

impl Operation {
    /// Every operation.
    pub const ALL: [Operation; 19] = [
        Self::Health,
        Self::ListFleets,
        Self::GetFleet,
        Self::PutFleet,
        Self::CreateMotor,
        Self::ListMotors,
        Self::GetMotor,
        Self::RetireMotor,
        Self::UploadCycles,
        Self::ListEstimates,
        Self::StartPrognosis,
        Self::ListJobs,
        Self::GetJob,
        Self::CancelJob,
        Self::GetRul,
        Self::ListRul,
        Self::WhatIf,
        Self::PlanMaintenance,
        Self::ManageTokens,
    ];

    /// The rule table: the role an operation requires (`None`: open to anyone).
    pub fn required_role(self) -> Option<Role> {
        use Operation as O;
        match self {
            O::Health => None,
            O::PutFleet | O::CreateMotor | O::UploadCycles => Some(Role::Ingest),
            O::ListFleets
            | O::GetFleet
            | O::ListMotors
            | O::GetMotor
            | O::ListEstimates
            | O::ListJobs
            | O::GetJob
            | O::GetRul
            | O::ListRul => Some(Role::Read),
            O::StartPrognosis | O::CancelJob | O::WhatIf | O::PlanMaintenance => Some(Role::Plan),
            O::RetireMotor | O::ManageTokens => Some(Role::Admin),
        }
    }

    /// snake_case name, for messages.
    pub fn as_str(self) -> &'static str {
        use Operation as O;
        match self {
            O::Health => "health",
            O::ListFleets => "list_fleets",
            O::GetFleet => "get_fleet",
            O::PutFleet => "put_fleet",
            O::CreateMotor => "create_motor",
            O::ListMotors => "list_motors",
            O::GetMotor => "get_motor",
            O::RetireMotor => "retire_motor",
            O::UploadCycles => "upload_cycles",
            O::ListEstimates => "list_estimates",
            O::StartPrognosis => "start_prognosis",
            O::ListJobs => "list_jobs",
            O::GetJob => "get_job",
            O::CancelJob => "cancel_job",
            O::GetRul => "get_rul",
            O::ListRul => "list_rul",
            O::WhatIf => "what_if",
            O::PlanMaintenance => "plan_maintenance",
            O::ManageTokens => "manage_tokens",
        }
    }
}

/// The authenticated caller, handed by the transport to the use cases.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Principal {
    /// The tenant whose objects the caller sees.
    pub tenant: String,
    /// The caller's role.
    pub role: Role,
    /// The token, or `None` with `--insecure-no-auth`.
    pub token_id: Option<i64>,
}

impl Principal {
    /// The caller of a server running with `--insecure-no-auth`: admin of the default tenant.
    pub fn insecure() -> Self {
        Self {
            tenant: DEFAULT_TENANT.to_owned(),
            role: Role::Admin,
            token_id: None,
        }
    }
}

/// Checks a tenant name: 1-64 of `A-Z a-z 0-9 . _ -`.
///
/// # Errors
/// [`AppError::InvalidInput`] on `field`.
pub fn validate_tenant(field: &str, tenant: &str) -> Result<(), AppError> {
    let ok = !tenant.is_empty()
        && tenant.len() <= 64
        && tenant
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'.' | b'_' | b'-'));
    if ok {
        Ok(())
    } else {
        Err(AppError::invalid(
            field,
            "a tenant is 1-64 of A-Z a-z 0-9 . _ -",
        ))
    }
}

/// A token just created: its row and the plaintext, which exists only here.
#[derive(Debug)]
pub struct NewToken {
    /// The stored row (hash only).
    pub row: TokenRow,
    /// `mphm_<id>_<secret>`: print it once, it cannot be recovered.
    pub token: String,
}

const PREFIX: &str = "mphm_";
const SECRET_BYTES: usize = 32;

fn random_bytes<const N: usize>() -> Result<[u8; N], AppError> {
    let mut b = [0u8; N];
    getrandom::fill(&mut b).map_err(|e| AppError::internal(format!("OS random source: {e}")))?;
    Ok(b)
}

fn mac(key: &[u8]) -> Result<HmacSha256, AppError> {
    HmacSha256::new_from_slice(key).map_err(|e| AppError::internal(format!("HMAC key: {e}")))
}

/// The server's HMAC key (created in the database on first use).
///
/// # Errors
/// Database errors, or no OS random source.
pub async fn server_key(store: &Store) -> Result<Vec<u8>, AppError> {
    let fresh: [u8; 32] = random_bytes()?;
    Ok(store.auth_key(&fresh).await?)
}

/// Creates a token for `tenant` with `role`; the plaintext is returned once and never stored.
///
/// # Errors
/// A bad tenant or label, database errors.
pub async fn create_token(
    store: &Store,
    tenant: &str,
    role: Role,
    label: Option<&str>,
) -> Result<NewToken, AppError> {
    validate_tenant("tenant", tenant)?;
    if let Some(l) = label
        && l.chars().count() > 200
    {
        return Err(AppError::invalid("label", "at most 200 characters"));
    }
    let key = server_key(store).await?;
    let secret = hex::encode(random_bytes::<SECRET_BYTES>()?);
    let mut m = mac(&key)?;
    m.update(secret.as_bytes());
    let hash = m.finalize().into_bytes().to_vec();
    let row = store
        .insert_token(tenant, role.as_str(), &hash, label)
        .await?;
    let token = format!("{PREFIX}{}_{secret}", row.token_id);
    Ok(NewToken { row, token })
}

/// Splits `mphm_<id>_<secret>` (None if it is not of that shape).
fn parse_token(token: &str) -> Option<(i64, &str)> {
    let rest = token.strip_prefix(PREFIX)?;
    let (id, secret) = rest.split_once('_')?;
    let id: i64 = id.parse().ok().filter(|&i| i > 0)?;
    (secret.len() == 2 * SECRET_BYTES && secret.bytes().all(|b| b.is_ascii_hexdigit()))
        .then_some((id, secret))
}

/// Requests per second and burst of one token (`serve --rate-limit-*`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RateLimit {
    /// Sustained requests per second.
    pub per_second: NonZeroU32,
    /// Requests allowed at once after an idle spell.
    pub burst: NonZeroU32,
}

/// How requests are authenticated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AuthMode {
    /// Bearer tokens required (the default).
    Tokens,
    /// Everyone is the default tenant's admin (`--insecure-no-auth`, loopback only).
    Disabled,
}

/// Authenticates bearer tokens, applies the rule table and the per-token rate limit.
/// Cheap to clone.
#[derive(Clone)]
pub struct Authenticator {
    inner: Arc<AuthInner>,
}

struct AuthInner {
    store: Store,
    /// `None` when auth is disabled.
    key: Option<Vec<u8>>,
    limiter: Option<DefaultKeyedRateLimiter<i64>>,
}

impl Authenticator {
    /// Loads (or creates) the server key unless auth is disabled.
    ///
    /// # Errors
    /// Database errors.
    pub async fn new(
        store: Store,
        mode: AuthMode,
        rate: Option<RateLimit>,
    ) -> Result<Self, AppError> {
        let key = match mode {
            AuthMode::Tokens => Some(server_key(&store).await?),
            AuthMode::Disabled => None,
        };
        let limiter =
            rate.map(|r| RateLimiter::keyed(Quota::per_second(r.per_second).allow_burst(r.burst)));
        Ok(Self {
            inner: Arc::new(AuthInner {
                store,
                key,
                limiter,
            }),
        })
    }

    /// True when every request is let through as [`Principal::insecure`].
    pub fn is_disabled(&self) -> bool {
        self.inner.key.is_none()
    }

    /// The principal behind an `Authorization` value (`Bearer mphm_…`).
    ///
    /// # Errors
    /// [`AppError::Unauthenticated`]: missing, malformed, unknown, revoked or wrong token (one
    /// message for the last four, so the answer tells nothing about which).
    pub async fn authenticate(&self, authorization: Option<&str>) -> Result<Principal, AppError> {
        let Some(key) = &self.inner.key else {
            return Ok(Principal::insecure());
        };
        let Some(value) = authorization else {
            return Err(AppError::unauthenticated(
                "missing bearer token (Authorization: Bearer mphm_…)",
            ));
        };
        let token = value
            .split_once(' ')
            .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
            .map(|(_, t)| t.trim())
            .ok_or_else(|| AppError::unauthenticated("the Authorization scheme must be Bearer"))?;
        let invalid = || AppError::unauthenticated("invalid or revoked token");
        let (id, secret) = parse_token(token).ok_or_else(invalid)?;
        let row = self.inner.store.get_token(id).await?.ok_or_else(invalid)?;
        let mut m = mac(key)?;
        m.update(secret.as_bytes());
        m.verify_slice(&row.hash).map_err(|_| invalid())?;
        if row.revoked_at.is_some() {
            return Err(invalid());
        }
        let role = Role::parse(&row.role)
            .map_err(|_| AppError::internal(format!("stored role of token {id}: {}", row.role)))?;
        Ok(Principal {
            tenant: row.tenant,
            role,
            token_id: Some(id),
        })
    }

    /// Authenticates, rate-limits (per token) and authorizes one call of `op`. `tenant` is the
    /// tenant the caller asks to act in (REST header / gRPC metadata `x-tenant`): an admin
    /// token may choose any tenant, other tokens only their own.
    ///
    /// # Errors
    /// [`AppError::Unauthenticated`], [`AppError::RateLimited`], [`AppError::PermissionDenied`],
    /// [`AppError::InvalidInput`] for a malformed tenant name.
    pub async fn check(
        &self,
        op: Operation,
        authorization: Option<&str>,
        tenant: Option<&str>,
    ) -> Result<Principal, AppError> {
        let mut principal = self.authenticate(authorization).await?;
        if let (Some(limiter), Some(id)) = (&self.inner.limiter, principal.token_id)
            && let Err(not_until) = limiter.check_key(&id)
        {
            let wait = not_until.wait_time_from(governor::clock::DefaultClock::default().now());
            return Err(AppError::RateLimited {
                retry_after_secs: u32::try_from(wait.as_secs_f64().ceil() as u64)
                    .unwrap_or(u32::MAX)
                    .max(1),
            });
        }
        if let Some(needed) = op.required_role()
            && !principal.role.grants(needed)
        {
            return Err(AppError::PermissionDenied {
                reason: format!(
                    "a {} token may not {} (needs {})",
                    principal.role.as_str(),
                    op.as_str(),
                    needed.as_str()
                ),
            });
        }
        if let Some(t) = tenant
            && t != principal.tenant
        {
            if principal.role != Role::Admin {
                return Err(AppError::permission_denied(
                    "only an admin token may choose a tenant (x-tenant)",
                ));
            }
            validate_tenant(TENANT_HEADER, t)?;
            principal.tenant = t.to_owned();
        }
        Ok(principal)
    }

    /// Drops rate-limit state of tokens idle long enough to be back at full burst.
    pub fn prune_rate_limits(&self) {
        if let Some(l) = &self.inner.limiter {
            l.retain_recent();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn role_hierarchy() {
        use Role::*;
        let grants: Vec<(Role, Role)> = Role::ALL
            .into_iter()
            .flat_map(|a| Role::ALL.into_iter().map(move |b| (a, b)))
            .filter(|(a, b)| a.grants(*b))
            .collect();
        assert_eq!(
            grants,
            vec![
                (Ingest, Ingest),
                (Read, Read),
                (Plan, Read),
                (Plan, Plan),
                (Admin, Ingest),
                (Admin, Read),
                (Admin, Plan),
                (Admin, Admin),
            ]
        );
    }

    #[test]
    fn token_shape() {
        let secret = "ab".repeat(32);
        assert_eq!(
            parse_token(&format!("mphm_12_{secret}")),
            Some((12, &*secret))
        );
        assert_eq!(parse_token(&format!("mphm_0_{secret}")), None);
        assert_eq!(parse_token(&format!("mphm_x_{secret}")), None);
        assert_eq!(parse_token(&format!("mphm_1_{}", &secret[1..])), None);
        assert_eq!(parse_token(&format!("xphm_1_{secret}")), None);
        assert_eq!(parse_token(&format!("mphm_1_{}g", &secret[1..])), None);
    }
}
