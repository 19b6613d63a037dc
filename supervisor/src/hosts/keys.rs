//! The credentials of the hosts' link: `supervisor keys init` writes them, and
//! [`Credentials::load`] reads one machine's back, checked before Zenoh sees them.
//!
//! A folder holds a CA (`ca.pem`, and `ca.key`, which never leaves the supervisor's
//! machine), one certificate and key per machine (`supervisor.pem`/`.key`,
//! `host-<name>.pem`/`.key`; the certificate's common name is that identity, which the
//! link's access rules check), and `seal.key`, the key orders, replies, frames and actions
//! are sealed with. Keys are written mode 0600 and refused when others may read them.

use crate::hosts::protocol::Secret;
use crate::usage::UsageError;
use std::io::Write;
use std::os::unix::fs::{OpenOptionsExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The CA's certificate, on every machine.
pub const CA_CERT: &str = "ca.pem";
/// The CA's key: only `keys init` uses it; keep it on the supervisor's machine.
pub const CA_KEY: &str = "ca.key";
/// The seal key, on every machine.
pub const SEAL_KEY: &str = "seal.key";
/// The supervisor's identity (its certificate's common name).
pub const SUPERVISOR: &str = "supervisor";
/// Longest credential file read.
const MAX_FILE: u64 = 64 * 1024;

/// Host `name`'s identity (its certificate's common name).
pub fn host_identity(name: &str) -> String {
    format!("host-{name}")
}

/// One machine's credentials, checked.
#[derive(Debug, Clone)]
pub struct Credentials {
    /// The CA's certificate.
    pub ca: PathBuf,
    /// This machine's certificate.
    pub cert: PathBuf,
    /// Its private key.
    pub key: PathBuf,
    /// The seal key.
    pub seal: Secret,
}

fn read_bounded(path: &Path, bad: &dyn Fn(String) -> UsageError) -> Result<Vec<u8>, UsageError> {
    use std::io::Read;
    let meta = std::fs::metadata(path).map_err(|e| bad(e.to_string()))?;
    if !meta.is_file() {
        return Err(bad("not a regular file".into()));
    }
    let mut b = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(MAX_FILE + 1).read_to_end(&mut b))
        .map_err(|e| bad(e.to_string()))?;
    if b.len() as u64 > MAX_FILE {
        return Err(bad(format!("longer than {MAX_FILE} bytes")));
    }
    Ok(b)
}

fn private(path: &Path, bad: &dyn Fn(String) -> UsageError) -> Result<(), UsageError> {
    let mode = std::fs::metadata(path)
        .map_err(|e| bad(e.to_string()))?
        .permissions()
        .mode()
        & 0o777;
    if mode & 0o077 != 0 {
        return Err(bad(format!(
            "mode {mode:04o}: a key must be readable by its owner only (chmod 600)"
        )));
    }
    Ok(())
}

fn der_of(pem_bytes: &[u8], bad: &dyn Fn(String) -> UsageError) -> Result<Vec<u8>, UsageError> {
    let (_, pem) = x509_parser::pem::parse_x509_pem(pem_bytes)
        .map_err(|e| bad(format!("not a PEM certificate: {e}")))?;
    Ok(pem.contents)
}

/// Checks `cert` (DER) as `identity`'s, valid now and signed by `ca` (DER).
fn check_cert(
    cert: &[u8],
    ca: &[u8],
    identity: &str,
    bad: &dyn Fn(String) -> UsageError,
) -> Result<Vec<u8>, UsageError> {
    use x509_parser::prelude::*;
    let (_, ca) = X509Certificate::from_der(ca).map_err(|e| bad(format!("CA: {e}")))?;
    let (_, c) = X509Certificate::from_der(cert).map_err(|e| bad(format!("not X.509: {e}")))?;
    let v = c.validity();
    if !v.is_valid() {
        let now = ASN1Time::now();
        return Err(bad(if now > v.not_after {
            format!(
                "expired on {} (make new keys: supervisor keys init)",
                v.not_after
            )
        } else {
            format!("not valid before {}", v.not_before)
        }));
    }
    let cn = c
        .subject()
        .iter_common_name()
        .next()
        .and_then(|n| n.as_str().ok())
        .unwrap_or("");
    if cn != identity {
        return Err(bad(format!(
            "the certificate of {cn:?}, not of {identity:?}"
        )));
    }
    c.verify_signature(Some(ca.public_key()))
        .map_err(|_| bad("not signed by this folder's CA (ca.pem)".into()))?;
    Ok(c.public_key().raw.to_vec())
}

impl Credentials {
    /// Reads and checks `identity`'s credentials in `dir`; anything missing, unreadable,
    /// open to others, expired, of another identity or not matching is a usage error
    /// naming the file (`flag` names where the folder came from).
    pub fn load(dir: &Path, identity: &str, flag: &str) -> Result<Self, UsageError> {
        let file = |name: &str| dir.join(name);
        let (ca, cert, key) = (
            file(CA_CERT),
            file(&format!("{identity}.pem")),
            file(&format!("{identity}.key")),
        );
        let bad_of = |p: &Path| {
            let p = p.to_path_buf();
            move |why: String| UsageError(format!("{flag}: {}: {why}", p.display()))
        };
        let ca_der = der_of(&read_bounded(&ca, &bad_of(&ca))?, &bad_of(&ca))?;
        {
            use x509_parser::prelude::*;
            let bad = bad_of(&ca);
            let (_, c) = X509Certificate::from_der(&ca_der).map_err(|e| bad(e.to_string()))?;
            if !c.validity().is_valid() {
                return Err(bad(format!(
                    "the CA expired on {} (make new keys: supervisor keys init)",
                    c.validity().not_after
                )));
            }
        }
        let cert_der = der_of(&read_bounded(&cert, &bad_of(&cert))?, &bad_of(&cert))?;
        let public = check_cert(&cert_der, &ca_der, identity, &bad_of(&cert))?;
        private(&key, &bad_of(&key))?;
        let key_text = String::from_utf8(read_bounded(&key, &bad_of(&key))?)
            .map_err(|_| bad_of(&key)("not a PEM key".into()))?;
        let pair = rcgen::KeyPair::from_pem(&key_text)
            .map_err(|e| bad_of(&key)(format!("not a PEM private key: {e}")))?;
        if rcgen::PublicKeyData::subject_public_key_info(&pair) != public {
            return Err(bad_of(&key)(format!(
                "does not match {} (the key of another certificate)",
                cert.display()
            )));
        }
        let seal = Secret::read(&file(SEAL_KEY), flag)?;
        Ok(Self {
            ca,
            cert,
            key,
            seal,
        })
    }
}

/// `supervisor keys`: make the link's credentials.
#[derive(clap::Args, Debug)]
pub struct KeysArgs {
    /// What to do.
    #[command(subcommand)]
    pub command: KeysCommand,
}

/// `supervisor keys …`.
#[derive(clap::Subcommand, Debug)]
pub enum KeysCommand {
    /// Write a CA, a certificate and key for the supervisor and for each host, and the
    /// seal key, into a new folder DIR.
    Init(InitArgs),
}

/// `supervisor keys init`.
#[derive(clap::Args, Debug)]
pub struct InitArgs {
    /// The folder to write (created; refused when it already holds keys).
    pub dir: PathBuf,
    /// The hosts' names, as their `supervisor host --name` says, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub hosts: Vec<String>,
    /// Days the certificates are valid from now.
    #[arg(long, default_value_t = 365)]
    pub days: u32,
}

fn write_new(path: &Path, text: &str, mode: u32) -> anyhow::Result<()> {
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(mode)
        .open(path)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    f.write_all(text.as_bytes())?;
    Ok(())
}

type Validity = (time::OffsetDateTime, time::OffsetDateTime);

/// Certificate parameters for `cn`, valid over `v`.
fn params(cn: &str, v: Validity) -> anyhow::Result<rcgen::CertificateParams> {
    let mut p = rcgen::CertificateParams::new(vec![cn.to_string()])?;
    p.distinguished_name
        .push(rcgen::DnType::CommonName, cn.to_string());
    (p.not_before, p.not_after) = v;
    Ok(p)
}

/// Writes a new folder of credentials for the supervisor and `hosts`, valid for `days`
/// from a day ago (some clock skew between machines).
pub fn init(dir: &Path, hosts: &[String], days: u32) -> anyhow::Result<()> {
    let now = time::OffsetDateTime::now_utc();
    init_valid(
        dir,
        hosts,
        now - time::Duration::days(1),
        now + time::Duration::days(i64::from(days)),
    )
}

fn init_valid(
    dir: &Path,
    hosts: &[String],
    not_before: time::OffsetDateTime,
    not_after: time::OffsetDateTime,
) -> anyhow::Result<()> {
    let v = (not_before, not_after);
    use rcgen::{BasicConstraints, ExtendedKeyUsagePurpose as Eku, IsCa, Issuer, KeyPair};
    if dir.join(CA_CERT).exists() || dir.join(SEAL_KEY).exists() {
        return Err(UsageError(format!(
            "{}: already holds keys; choose a new folder",
            dir.display()
        ))
        .into());
    }
    std::fs::create_dir_all(dir)?;
    std::fs::set_permissions(dir, std::fs::Permissions::from_mode(0o700))?;
    let ca_key = KeyPair::generate()?;
    let mut ca = params("swarm CA", v)?;
    ca.is_ca = IsCa::Ca(BasicConstraints::Constrained(0));
    ca.key_usages = vec![
        rcgen::KeyUsagePurpose::KeyCertSign,
        rcgen::KeyUsagePurpose::DigitalSignature,
    ];
    let ca_cert = ca.self_signed(&ca_key)?;
    write_new(&dir.join(CA_CERT), &ca_cert.pem(), 0o644)?;
    write_new(&dir.join(CA_KEY), &ca_key.serialize_pem(), 0o600)?;
    let issuer = Issuer::new(ca, ca_key);
    let ids = std::iter::once(SUPERVISOR.to_string()).chain(hosts.iter().map(|h| host_identity(h)));
    for id in ids {
        let key = KeyPair::generate()?;
        let mut p = params(&id, v)?;
        p.extended_key_usages = vec![Eku::ServerAuth, Eku::ClientAuth];
        let cert = p.signed_by(&key, &issuer)?;
        write_new(&dir.join(format!("{id}.pem")), &cert.pem(), 0o644)?;
        write_new(&dir.join(format!("{id}.key")), &key.serialize_pem(), 0o600)?;
    }
    let seal: [u8; 32] = rand::random();
    let hex: String = seal.iter().map(|b| format!("{b:02x}")).collect();
    write_new(&dir.join(SEAL_KEY), &(hex + "\n"), 0o600)?;
    Ok(())
}

/// Runs `supervisor keys …`: exit 0, or 2 on bad arguments.
pub fn main(a: &KeysArgs) -> anyhow::Result<u8> {
    let KeysCommand::Init(a) = &a.command;
    for h in &a.hosts {
        if !crate::hosts::protocol::valid_name(h) {
            return Err(UsageError(format!(
                "--hosts {h:?}: letters, digits, '-', '_' and '.' only, 1 to 64 of them"
            ))
            .into());
        }
    }
    if a.days == 0 {
        return Err(UsageError("--days 0: at least 1".into()).into());
    }
    init(&a.dir, &a.hosts, a.days)?;
    let d = a.dir.display();
    say!(
        "keys for the supervisor and {} host(s) in {d}",
        a.hosts.len()
    );
    for h in &a.hosts {
        say!(
            "  host {h}: copy {d}/{{{CA_CERT},{SEAL_KEY},host-{h}.pem,host-{h}.key}} to its keys folder"
        );
    }
    say!("  keep {d}/{CA_KEY} on this machine only");
    Ok(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("keys-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn keys_made_by_init_load_and_each_fault_names_its_file() {
        let d = scratch("load");
        init(&d, &["b".into(), "c".into()], 30).unwrap();
        assert!(Credentials::load(&d, SUPERVISOR, "--keys").is_ok());
        assert!(Credentials::load(&d, &host_identity("b"), "--keys").is_ok());
        let mode = |f: &str| std::fs::metadata(d.join(f)).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode("host-b.key"), 0o600);
        assert_eq!(mode(SEAL_KEY), 0o600);
        assert_eq!(mode(CA_KEY), 0o600);
        // A host not made: missing file, named.
        let e = Credentials::load(&d, &host_identity("x"), "--keys")
            .unwrap_err()
            .0;
        assert!(e.contains("host-x.pem"), "{e}");
        // Another host's key beside b's certificate.
        std::fs::copy(d.join("host-c.key"), d.join("host-b.key")).unwrap();
        let e = Credentials::load(&d, &host_identity("b"), "--keys")
            .unwrap_err()
            .0;
        assert!(
            e.contains("host-b.key") && e.contains("does not match"),
            "{e}"
        );
        // c's certificate under b's name.
        std::fs::copy(d.join("host-c.pem"), d.join("host-b.pem")).unwrap();
        let e = Credentials::load(&d, &host_identity("b"), "--keys")
            .unwrap_err()
            .0;
        assert!(e.contains("host-b.pem") && e.contains("host-c"), "{e}");
        // A key others may read.
        std::fs::set_permissions(d.join("host-c.key"), std::fs::Permissions::from_mode(0o644))
            .unwrap();
        let e = Credentials::load(&d, &host_identity("c"), "--keys")
            .unwrap_err()
            .0;
        assert!(e.contains("host-c.key") && e.contains("0644"), "{e}");
        // A second init into the same folder is refused.
        assert!(init(&d, &["b".into()], 30).is_err());
        std::fs::remove_dir_all(&d).unwrap();
    }

    #[test]
    fn an_expired_or_foreign_certificate_is_refused_naming_it() {
        let (d, other) = (scratch("expired"), scratch("other"));
        init(&d, &["b".into()], 30).unwrap();
        init(&other, &["b".into()], 30).unwrap();
        // b's certificate from another folder: another CA.
        std::fs::copy(other.join("host-b.pem"), d.join("host-b.pem")).unwrap();
        std::fs::copy(other.join("host-b.key"), d.join("host-b.key")).unwrap();
        let e = Credentials::load(&d, &host_identity("b"), "--keys")
            .unwrap_err()
            .0;
        assert!(e.contains("host-b.pem") && e.contains("CA"), "{e}");
        // An expired folder.
        let old = scratch("old");
        let now = time::OffsetDateTime::now_utc();
        init_valid(
            &old,
            &["b".into()],
            now - time::Duration::days(10),
            now - time::Duration::days(2),
        )
        .unwrap();
        let e = Credentials::load(&old, SUPERVISOR, "--keys").unwrap_err().0;
        assert!(e.contains("ca.pem") && e.contains("expired"), "{e}");
        std::fs::remove_dir_all(&old).unwrap();
        std::fs::remove_dir_all(&d).unwrap();
        std::fs::remove_dir_all(&other).unwrap();
    }
}
