//! Bearer-token authentication for every RPC except gRPC health.
//!
//! Two roles with separate tokens: clients (the `stirl` CLI) may call the job
//! API, workers may open worker sessions. Either token may use reflection. A
//! request with no token or an unknown one gets UNAUTHENTICATED; the other
//! role's token gets PERMISSION_DENIED. Tokens are compared in constant time
//! and never printed (`Secret`'s `Debug` is redacted).

use std::sync::Arc;
use subtle::ConstantTimeEq;
use tonic::{Request, Status};

/// Shortest token accepted, so that a typo such as `STIRL_CLIENT_TOKEN=1` is refused.
pub const MIN_TOKEN_CHARS: usize = 16;

/// A token that never shows up in `Debug` output or logs.
#[derive(Clone, PartialEq, Eq)]
pub struct Secret(Arc<str>);

impl Secret {
    /// Validates a token: at least `MIN_TOKEN_CHARS` printable ASCII characters, no spaces
    /// (it travels in an HTTP/2 header).
    pub fn new(token: &str) -> Result<Self, String> {
        if token.chars().count() < MIN_TOKEN_CHARS {
            return Err(format!("must be at least {MIN_TOKEN_CHARS} characters (generate one with `openssl rand -hex 32`)"));
        }
        if !token.bytes().all(|b| b.is_ascii_graphic()) {
            return Err("must be printable ASCII without spaces".into());
        }
        Ok(Self(token.into()))
    }

    /// A fresh random token (256 bits, hex), as embedded mode uses.
    pub fn generate() -> Self {
        let bytes: [u8; 32] = rand::random();
        Self(bytes.iter().map(|b| format!("{b:02x}")).collect::<String>().into())
    }

    pub fn expose(&self) -> &str {
        &self.0
    }

    fn matches(&self, presented: &[u8]) -> bool {
        self.0.as_bytes().ct_eq(presented).into()
    }
}

impl std::fmt::Debug for Secret {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Secret(<redacted>)")
    }
}

impl std::str::FromStr for Secret {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Secret::new(s)
    }
}

/// The two tokens, or none (authentication disabled, loopback only unless forced).
#[derive(Debug, Clone, Default)]
pub struct Tokens {
    pub client: Option<Secret>,
    pub worker: Option<Secret>,
}

impl Tokens {
    pub fn enabled(&self) -> bool {
        self.client.is_some()
    }
}

/// Who may pass a guard.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Client,
    Worker,
    /// Either token (reflection).
    Any,
}

/// A tonic interceptor admitting one role.
#[derive(Debug, Clone)]
pub struct Guard {
    tokens: Arc<Tokens>,
    allow: Role,
    service: &'static str,
}

impl Guard {
    pub fn new(tokens: Arc<Tokens>, allow: Role, service: &'static str) -> Self {
        Self { tokens, allow, service }
    }

    fn check(&self, metadata: &tonic::metadata::MetadataMap) -> Result<(), Status> {
        let (Some(client), Some(worker)) = (&self.tokens.client, &self.tokens.worker) else {
            return Ok(());
        };
        let Some(value) = metadata.get("authorization") else {
            return Err(Status::unauthenticated(format!("{}: missing token (send metadata `authorization: Bearer <token>`)", self.service)));
        };
        let presented = value
            .as_bytes()
            .strip_prefix(b"Bearer ")
            .ok_or_else(|| Status::unauthenticated(format!("{}: the authorization metadata must be `Bearer <token>`", self.service)))?;
        let is_client = client.matches(presented);
        let is_worker = worker.matches(presented);
        let admitted = match self.allow {
            Role::Client => is_client,
            Role::Worker => is_worker,
            Role::Any => is_client || is_worker,
        };
        match (admitted, is_client, is_worker) {
            (true, _, _) => Ok(()),
            (false, _, true) => Err(Status::permission_denied(format!("{}: a worker token cannot call this service; use the client token", self.service))),
            (false, true, _) => Err(Status::permission_denied(format!("{}: a client token cannot open worker sessions; use the worker token", self.service))),
            (false, false, false) => Err(Status::unauthenticated(format!("{}: wrong token", self.service))),
        }
    }
}

impl tonic::service::Interceptor for Guard {
    fn call(&mut self, request: Request<()>) -> Result<Request<()>, Status> {
        self.check(request.metadata())?;
        Ok(request)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tonic::Code;

    const CLIENT: &str = "client-token-0123456789";
    const WORKER: &str = "worker-token-0123456789";

    fn guard(allow: Role) -> Guard {
        let tokens = Tokens { client: Some(Secret::new(CLIENT).unwrap()), worker: Some(Secret::new(WORKER).unwrap()) };
        Guard::new(Arc::new(tokens), allow, "stirl.v1.JobService")
    }

    fn code(g: &Guard, header: Option<&str>) -> Option<Code> {
        let mut md = tonic::metadata::MetadataMap::new();
        if let Some(h) = header {
            md.insert("authorization", h.parse().unwrap());
        }
        g.check(&md).err().map(|s| s.code())
    }

    #[test]
    fn each_role_is_admitted_only_with_its_own_token() {
        let jobs = guard(Role::Client);
        assert_eq!(code(&jobs, Some(&format!("Bearer {CLIENT}"))), None);
        assert_eq!(code(&jobs, Some(&format!("Bearer {WORKER}"))), Some(Code::PermissionDenied));
        let workers = guard(Role::Worker);
        assert_eq!(code(&workers, Some(&format!("Bearer {WORKER}"))), None);
        assert_eq!(code(&workers, Some(&format!("Bearer {CLIENT}"))), Some(Code::PermissionDenied));
        let any = guard(Role::Any);
        assert_eq!(code(&any, Some(&format!("Bearer {CLIENT}"))), None);
        assert_eq!(code(&any, Some(&format!("Bearer {WORKER}"))), None);
    }

    #[test]
    fn missing_malformed_and_wrong_tokens_are_unauthenticated() {
        let g = guard(Role::Any);
        assert_eq!(code(&g, None), Some(Code::Unauthenticated));
        assert_eq!(code(&g, Some(CLIENT)), Some(Code::Unauthenticated), "no Bearer prefix");
        assert_eq!(code(&g, Some("Bearer client-token-012345678")), Some(Code::Unauthenticated), "a prefix of the token");
        assert_eq!(code(&g, Some(&format!("Bearer {CLIENT}x"))), Some(Code::Unauthenticated));
    }

    #[test]
    fn no_tokens_means_open() {
        let g = Guard::new(Arc::new(Tokens::default()), Role::Client, "x");
        assert_eq!(code(&g, None), None);
    }

    #[test]
    fn secrets_are_validated_and_never_printed() {
        assert!(Secret::new("short").unwrap_err().contains("at least 16"));
        assert!(Secret::new("has a space in it here").is_err());
        let s = Secret::new(CLIENT).unwrap();
        assert!(!format!("{s:?}").contains(CLIENT));
        assert!(!format!("{:?}", Tokens { client: Some(s.clone()), worker: Some(s) }).contains(CLIENT));
    }
}
