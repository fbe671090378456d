//! Which webhook URLs the service calls: http(s), of bounded length, and by default only hosts on public networks.
//!
//! A webhook makes the service open a connection where a tenant says. Without a check, a tenant
//! could make it reach the machine's own loopback services or its private and link-local
//! neighbours (cloud metadata at 169.254.169.254, databases on 10.x): server-side request
//! forgery. URLs are checked when they are given (the host literally, then its name resolved)
//! and again at every delivery, where the resolver of the delivery client refuses a name whose
//! addresses are not public, so that a name that changes its answer after the submission (DNS
//! rebinding) is caught on the addresses actually connected to. Self-hosted set-ups whose
//! receivers live on a private network opt in with `--webhook-allow-private-networks`.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::time::Duration;

/// Longest webhook URL accepted, in bytes (URLs beyond about 2000 bytes are not portable).
pub const WEBHOOK_URL_BYTES_MAX: usize = 2048;

/// How long a submission waits for the host name of its webhook URL to resolve.
const RESOLVE_TIMEOUT: Duration = Duration::from_secs(2);

/// Which networks webhooks may reach.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct WebhookPolicy {
    /// Also loopback, private, link-local and other non-public addresses (self-hosted set-ups).
    pub allow_private_networks: bool,
}

/// Why a webhook URL is refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum WebhookUrlError {
    #[error("webhook_url has {bytes} bytes; the limit is {WEBHOOK_URL_BYTES_MAX}")]
    TooLong { bytes: usize },
    #[error("webhook_url must be an http or https URL with a host")]
    NotHttp,
    #[error(
        "webhook_url host {host} is {address}, a loopback, private, link-local or otherwise non-public address; this server delivers webhooks to public addresses only"
    )]
    NotPublic { host: String, address: IpAddr },
    #[error(
        "webhook_url host {host} names this machine; this server delivers webhooks to public addresses only"
    )]
    LocalName { host: String },
}

impl WebhookUrlError {
    /// Stable problem code.
    pub fn code(&self) -> &'static str {
        match self {
            WebhookUrlError::TooLong { .. } => "webhook_url_too_long",
            WebhookUrlError::NotHttp => "invalid_webhook_url",
            WebhookUrlError::NotPublic { .. } | WebhookUrlError::LocalName { .. } => {
                "webhook_url_not_public"
            }
        }
    }
}

/// The URL when its form, length and literal host are acceptable; host names are not resolved.
pub fn checked_url(url: &str, policy: WebhookPolicy) -> Result<url::Url, WebhookUrlError> {
    if url.len() > WEBHOOK_URL_BYTES_MAX {
        return Err(WebhookUrlError::TooLong { bytes: url.len() });
    }
    let parsed = url::Url::parse(url).map_err(|_| WebhookUrlError::NotHttp)?;
    if !matches!(parsed.scheme(), "http" | "https") {
        return Err(WebhookUrlError::NotHttp);
    }
    let host = parsed.host().ok_or(WebhookUrlError::NotHttp)?.to_owned();
    if policy.allow_private_networks {
        return Ok(parsed);
    }
    // The URL parser has already normalised numeric hosts (`127.1`, `0x7f000001`) to addresses.
    let address = match &host {
        url::Host::Ipv4(a) => Some(IpAddr::V4(*a)),
        url::Host::Ipv6(a) => Some(IpAddr::V6(*a)),
        url::Host::Domain(name) => {
            let name = name.trim_end_matches('.').to_ascii_lowercase();
            if name == "localhost" || name.ends_with(".localhost") {
                return Err(WebhookUrlError::LocalName {
                    host: host.to_string(),
                });
            }
            None
        }
    };
    if let Some(address) = address.filter(|a| !is_public(*a)) {
        return Err(WebhookUrlError::NotPublic {
            host: host.to_string(),
            address,
        });
    }
    Ok(parsed)
}

/// `checked_url`, and, when the host name resolves within a short wait, every address it
/// resolves to public. A name that does not resolve now is accepted: delivery checks again.
pub async fn resolved_checked_url(
    url: &str,
    policy: WebhookPolicy,
) -> Result<url::Url, WebhookUrlError> {
    let parsed = checked_url(url, policy)?;
    if policy.allow_private_networks {
        return Ok(parsed);
    }
    if let Some(url::Host::Domain(name)) = parsed.host() {
        let port = parsed.port_or_known_default().unwrap_or(443);
        let lookup = tokio::net::lookup_host((name, port));
        if let Ok(Ok(addresses)) = tokio::time::timeout(RESOLVE_TIMEOUT, lookup).await
            && let Some(address) = addresses.map(|a| a.ip()).find(|a| !is_public(*a))
        {
            return Err(WebhookUrlError::NotPublic {
                host: name.to_string(),
                address,
            });
        }
    }
    Ok(parsed)
}

/// Whether an address is on the public internet: not loopback, private, link-local, shared
/// (carrier-grade NAT), unspecified, broadcast, multicast, documentation, benchmarking or
/// reserved; IPv6 addresses that embed an IPv4 address are judged by it.
pub fn is_public(address: IpAddr) -> bool {
    match address {
        IpAddr::V4(a) => is_public_v4(a),
        IpAddr::V6(a) => is_public_v6(a),
    }
}

fn is_public_v4(a: Ipv4Addr) -> bool {
    let [first, second, third, _] = a.octets();
    let shared = first == 100 && (64..128).contains(&second);
    let this_network = first == 0;
    let protocol_assignments = first == 192 && second == 0 && third == 0;
    let benchmarking = first == 198 && (second == 18 || second == 19);
    let reserved = first >= 240;
    !(a.is_loopback()
        || a.is_private()
        || a.is_link_local()
        || a.is_unspecified()
        || a.is_broadcast()
        || a.is_multicast()
        || a.is_documentation()
        || shared
        || this_network
        || protocol_assignments
        || benchmarking
        || reserved)
}

fn is_public_v6(a: Ipv6Addr) -> bool {
    if let Some(v4) = a.to_ipv4_mapped() {
        return is_public_v4(v4);
    }
    let s = a.segments();
    // NAT64 (64:ff9b::/96) carries an IPv4 address in its last 32 bits.
    if s[..6] == [0x64, 0xff9b, 0, 0, 0, 0] {
        let [a, b, c, d] = [s[6] >> 8, s[6] & 0xff, s[7] >> 8, s[7] & 0xff].map(|x| x as u8);
        return is_public_v4(Ipv4Addr::new(a, b, c, d));
    }
    let ipv4_compatible = s[..6] == [0; 6];
    let site_local = (s[0] & 0xffc0) == 0xfec0;
    let documentation = s[0] == 0x2001 && s[1] == 0x0db8;
    !(a.is_loopback()
        || a.is_unspecified()
        || a.is_multicast()
        || a.is_unique_local()
        || a.is_unicast_link_local()
        || ipv4_compatible
        || site_local
        || documentation)
}

/// The delivery client's resolver when private networks are not allowed: it answers a name's
/// addresses only when all of them are public, so the check holds for the very addresses the
/// client connects to.
pub struct PublicOnlyResolver;

impl reqwest::dns::Resolve for PublicOnlyResolver {
    fn resolve(&self, name: reqwest::dns::Name) -> reqwest::dns::Resolving {
        let host = name.as_str().to_string();
        Box::pin(async move {
            let addresses: Vec<SocketAddr> =
                tokio::net::lookup_host((host.as_str(), 0)).await?.collect();
            if let Some(address) = addresses.iter().map(|a| a.ip()).find(|a| !is_public(*a)) {
                let refused: Box<dyn std::error::Error + Send + Sync> =
                    Box::new(WebhookUrlError::NotPublic { host, address });
                return Err(refused);
            }
            let addresses: reqwest::dns::Addrs = Box::new(addresses.into_iter());
            Ok(addresses)
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STRICT: WebhookPolicy = WebhookPolicy {
        allow_private_networks: false,
    };
    const OPEN: WebhookPolicy = WebhookPolicy {
        allow_private_networks: true,
    };

    #[test]
    fn non_public_hosts_are_refused_unless_allowed() {
        for url in [
            "http://127.0.0.1:8080/hook",
            "http://127.1/hook",
            "http://0x7f000001/hook",
            "http://2130706433/hook",
            "http://10.1.2.3/hook",
            "http://172.16.0.1/hook",
            "http://192.168.1.1/hook",
            "http://169.254.169.254/latest/meta-data",
            "http://100.64.0.1/hook",
            "http://0.0.0.0/hook",
            "http://[::1]/hook",
            "http://[::]/hook",
            "http://[fe80::1]/hook",
            "http://[fd00::1]/hook",
            "http://[fc00::1]/hook",
            "http://[::ffff:127.0.0.1]/hook",
            "http://[::ffff:10.0.0.1]/hook",
            "http://[64:ff9b::a00:1]/hook",
            "https://localhost/hook",
            "https://LOCALHOST./hook",
            "https://api.localhost/hook",
        ] {
            let e = checked_url(url, STRICT).unwrap_err();
            assert_eq!(e.code(), "webhook_url_not_public", "{url}: {e}");
            checked_url(url, OPEN).unwrap();
        }
    }

    #[test]
    fn public_hosts_pass() {
        for url in [
            "https://hooks.example.com/auxetic",
            "http://93.184.216.34/hook",
            "https://[2606:2800:220:1:248:1893:25c8:1946]/hook",
            "http://[::ffff:93.184.216.34]/hook",
        ] {
            checked_url(url, STRICT).unwrap();
        }
        assert!(is_public("8.8.8.8".parse().unwrap()));
        assert!(!is_public("192.0.2.1".parse().unwrap()));
        assert!(!is_public("255.255.255.255".parse().unwrap()));
        assert!(!is_public("2001:db8::1".parse().unwrap()));
    }

    #[test]
    fn form_and_length_are_checked_under_any_policy() {
        for policy in [STRICT, OPEN] {
            assert_eq!(
                checked_url("ftp://example.com/x", policy).unwrap_err(),
                WebhookUrlError::NotHttp
            );
            assert_eq!(
                checked_url("not a url", policy).unwrap_err(),
                WebhookUrlError::NotHttp
            );
            let long = format!("https://example.com/{}", "a".repeat(WEBHOOK_URL_BYTES_MAX));
            assert_eq!(
                checked_url(&long, policy).unwrap_err().code(),
                "webhook_url_too_long"
            );
        }
        let longest = format!(
            "https://example.com/{}",
            "a".repeat(WEBHOOK_URL_BYTES_MAX - "https://example.com/".len())
        );
        checked_url(&longest, STRICT).unwrap();
    }

    #[tokio::test]
    async fn names_are_judged_by_the_addresses_they_resolve_to() {
        // The machine's own host name is not spelled `localhost`, so only its resolution
        // (usually to a loopback address, through /etc/hosts) can refuse it.
        let name = std::fs::read_to_string("/proc/sys/kernel/hostname")
            .unwrap()
            .trim()
            .to_string();
        let url = format!("http://{name}/hook");
        let addresses: Vec<IpAddr> = tokio::net::lookup_host((name.as_str(), 80))
            .await
            .map(|a| a.map(|a| a.ip()).collect())
            .unwrap_or_default();
        let verdict = resolved_checked_url(&url, STRICT).await;
        if addresses.iter().any(|a| !is_public(*a)) {
            let e = verdict.unwrap_err();
            assert!(matches!(e, WebhookUrlError::NotPublic { .. }), "{e}");
        } else {
            verdict.unwrap();
        }
        resolved_checked_url(&url, OPEN).await.unwrap();
    }

    #[tokio::test]
    async fn the_delivery_resolver_refuses_private_answers() {
        use reqwest::dns::Resolve;
        let name: reqwest::dns::Name = "localhost".parse().unwrap();
        let refused = match PublicOnlyResolver.resolve(name).await {
            Ok(_) => panic!("localhost resolved through the public-only resolver"),
            Err(e) => e.to_string(),
        };
        assert!(refused.contains("public addresses only"), "{refused}");
    }
}
