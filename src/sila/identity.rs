//! The server's identity, kept across restarts: its UUID (made once, "the same for all
//! times", as `SiLAService` requires) and the name `SetServerName` last gave it.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::SilaError;

/// The name a new server starts with.
pub const DEFAULT_NAME: &str = "labrun bench";
/// The longest name `SiLAService` allows, in characters.
pub const MAX_NAME: usize = 255;

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Identity {
    pub uuid: String,
    pub name: String,
    #[serde(skip)]
    path: PathBuf,
}

/// Whether `s` is a UUID as `SiLAService` writes one: 36 characters, lower-case hex in
/// groups of 8-4-4-4-12.
pub fn is_uuid(s: &str) -> bool {
    let groups: Vec<&str> = s.split('-').collect();
    s.len() == 36
        && groups.iter().map(|g| g.len()).eq([8, 4, 4, 4, 12])
        && groups
            .iter()
            .all(|g| g.bytes().all(|b| matches!(b, b'0'..=b'9' | b'a'..=b'f')))
}

/// A random (version 4) UUID from the system's random source.
pub fn new_uuid() -> String {
    use rand::RngCore;
    let mut b = [0u8; 16];
    rand::rngs::OsRng.fill_bytes(&mut b);
    b[6] = (b[6] & 0x0f) | 0x40;
    b[8] = (b[8] & 0x3f) | 0x80;
    let hex: String = b.iter().map(|x| format!("{x:02x}")).collect();
    format!(
        "{}-{}-{}-{}-{}",
        &hex[0..8],
        &hex[8..12],
        &hex[12..16],
        &hex[16..20],
        &hex[20..32]
    )
}

impl Identity {
    /// The identity kept at `path`, or a new one written there when there is none. A file
    /// that is there but unreadable, or not an identity, is an error: it is never replaced,
    /// since a new UUID would make the bench a stranger to its orchestrator.
    pub fn load_or_create(path: &Path) -> Result<Identity, SilaError> {
        let bad = |why: String| SilaError::Identity {
            path: path.display().to_string(),
            why,
        };
        match std::fs::read(path) {
            Ok(bytes) => {
                if bytes.len() > 64 * 1024 {
                    return Err(bad("it is larger than an identity can be".into()));
                }
                let mut id: Identity = serde_json::from_slice(&bytes)
                    .map_err(|e| bad(format!("it is not an identity: {e}")))?;
                if !is_uuid(&id.uuid) {
                    return Err(bad(format!(
                        "`{}` is not a lower-case UUID",
                        crate::diag::shown(&id.uuid, 60)
                    )));
                }
                if id.name.chars().count() > MAX_NAME {
                    return Err(bad(format!(
                        "its name is longer than {MAX_NAME} characters"
                    )));
                }
                id.path = path.to_owned();
                Ok(id)
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let id = Identity {
                    uuid: new_uuid(),
                    name: DEFAULT_NAME.into(),
                    path: path.to_owned(),
                };
                id.save().map_err(|e| bad(e.to_string()))?;
                Ok(id)
            }
            Err(e) => Err(bad(e.to_string())),
        }
    }

    /// Gives the server a new name, kept before this returns.
    pub fn rename(&mut self, name: &str) -> std::io::Result<()> {
        let old = std::mem::replace(&mut self.name, name.to_owned());
        self.save().inspect_err(|_| self.name = old)
    }

    /// Writes the identity next to its file and renames it over, so that a crash mid-write
    /// leaves the old one.
    fn save(&self) -> std::io::Result<()> {
        if let Some(dir) = self.path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let tmp = self.path.with_extension("json.tmp");
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)? + "\n";
        {
            use std::io::Write;
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(text.as_bytes())?;
            f.sync_all()?;
        }
        std::fs::rename(&tmp, &self.path)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_new_uuid_is_a_version_4_uuid_of_the_form_silaservice_reports() {
        let a = new_uuid();
        assert!(is_uuid(&a), "{a}");
        assert_eq!(&a[14..15], "4");
        assert!(matches!(&a[19..20], "8" | "9" | "a" | "b"), "{a}");
        assert_ne!(a, new_uuid());
        assert!(!is_uuid("ABCDEF01-0000-4000-8000-000000000000"));
        assert!(!is_uuid("abcdef010000-4000-8000-000000000000-"));
    }

    #[test]
    fn the_identity_is_kept_and_a_broken_file_is_refused_not_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/sila-server.json");
        let mut a = Identity::load_or_create(&path).unwrap();
        assert_eq!(a.name, DEFAULT_NAME);
        a.rename("Bench 2").unwrap();
        let b = Identity::load_or_create(&path).unwrap();
        assert_eq!(
            (b.uuid.as_str(), b.name.as_str()),
            (a.uuid.as_str(), "Bench 2")
        );

        std::fs::write(&path, "{\"uuid\": \"not-a-uuid\", \"name\": \"x\"}").unwrap();
        let e = Identity::load_or_create(&path).unwrap_err();
        assert!(matches!(e, SilaError::Identity { .. }), "{e:?}");
        assert!(std::fs::read_to_string(&path)
            .unwrap()
            .contains("not-a-uuid"));
        std::fs::write(&path, "{").unwrap();
        assert!(Identity::load_or_create(&path).is_err());
    }
}
