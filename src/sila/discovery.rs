//! The server announced over DNS-SD (SiLA 2 Part B, "Discovery"): a `_sila._tcp` service
//! whose instance name is the server's UUID, with the TXT records the standard names
//! (`version`, `server_name`, `description`, and with TLS the certificate's PEM lines as
//! `ca0`, `ca1`, …), so that a lab's orchestrator finds every bench on its network.

use std::net::{IpAddr, SocketAddr};

use super::SilaError;

pub const SERVICE_TYPE: &str = "_sila._tcp.local.";

/// A TXT record's `key=value` is at most 255 bytes: the value cut to fit, at a character.
fn fit(key: &str, value: &str) -> String {
    let room = 255 - key.len() - 1;
    let mut end = value.len().min(room);
    while !value.is_char_boundary(end) {
        end -= 1;
    }
    value[..end].to_owned()
}

/// The TXT records of a server.
pub fn records(
    version: &str,
    name: &str,
    description: &str,
    ca: Option<&str>,
) -> Vec<(String, String)> {
    let mut r = vec![
        ("version".to_owned(), fit("version", version)),
        ("server_name".to_owned(), fit("server_name", name)),
        ("description".to_owned(), fit("description", description)),
    ];
    if let Some(pem) = ca {
        r.extend(
            pem.lines()
                .filter(|l| !l.is_empty())
                .enumerate()
                .map(|(i, l)| (format!("ca{i}"), l.to_owned())),
        );
    }
    r
}

/// The addresses a client on the network reaches a server listening on `ip` at: that
/// address, or, for any address (0.0.0.0), every address of this host's interfaces but
/// loopback.
pub fn addresses(ip: IpAddr) -> Vec<IpAddr> {
    if !ip.is_unspecified() {
        return vec![ip];
    }
    let mut v: Vec<IpAddr> = if_addrs::get_if_addrs()
        .unwrap_or_default()
        .into_iter()
        .filter(|i| !i.is_loopback())
        .map(|i| i.ip())
        .filter(|a| a.is_ipv4() == ip.is_ipv4() || ip.is_ipv6())
        .collect();
    v.sort();
    v.dedup();
    v
}

/// The announcement, withdrawn when dropped.
pub struct Announcer {
    daemon: mdns_sd::ServiceDaemon,
    fullname: String,
}

/// Announces the server listening at `addr`.
pub fn announce(
    uuid: &str,
    addr: SocketAddr,
    txt: &[(String, String)],
) -> Result<Announcer, SilaError> {
    let bad = |e: mdns_sd::Error| SilaError::Discovery(e.to_string());
    let daemon = mdns_sd::ServiceDaemon::new().map_err(bad)?;
    let ips = addresses(addr.ip());
    if addr.ip().is_loopback() {
        // Only this host can reach it: announced on its loopback interface.
        daemon
            .enable_interface(if addr.ip().is_ipv4() {
                mdns_sd::IfKind::LoopbackV4
            } else {
                mdns_sd::IfKind::LoopbackV6
            })
            .map_err(bad)?;
    }
    let host = format!("labrun-{}.local.", &uuid[..8]);
    let props: Vec<(&str, &str)> = txt.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    let info =
        mdns_sd::ServiceInfo::new(SERVICE_TYPE, uuid, &host, &ips[..], addr.port(), &props[..])
            .map_err(bad)?;
    let fullname = info.get_fullname().to_owned();
    daemon.register(info).map_err(bad)?;
    Ok(Announcer { daemon, fullname })
}

impl Drop for Announcer {
    fn drop(&mut self) {
        // A goodbye, so that browsers forget the server at once; then the daemon stops.
        if let Ok(rx) = self.daemon.unregister(&self.fullname) {
            let _ = rx.recv_timeout(std::time::Duration::from_secs(1));
        }
        let _ = self.daemon.shutdown();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn txt_records_fit_dns_sd_and_carry_the_certificate_line_by_line() {
        let long = "é".repeat(300);
        let r = records(
            "0.1.0",
            &long,
            "d",
            Some("-----BEGIN CERTIFICATE-----\nAAAA\n-----END CERTIFICATE-----\n"),
        );
        for (k, v) in &r {
            assert!(k.len() + 1 + v.len() <= 255, "{k}");
        }
        assert_eq!(r[3], ("ca0".into(), "-----BEGIN CERTIFICATE-----".into()));
        assert_eq!(r[5], ("ca2".into(), "-----END CERTIFICATE-----".into()));
        assert_eq!(
            addresses("10.1.2.3".parse().unwrap()),
            vec!["10.1.2.3".parse::<IpAddr>().unwrap()]
        );
        assert!(addresses("0.0.0.0".parse().unwrap())
            .iter()
            .all(|a| !a.is_loopback()));
    }
}
