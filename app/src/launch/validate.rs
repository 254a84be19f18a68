//! Checks of a launch file beyond its schema; each error names the field.

use std::collections::BTreeMap;

use super::Launch;

/// Keys beside the schema's must be tables (a backend's section): anything
/// else is a mistake, named.
fn only_tables(field: &str, tables: &BTreeMap<String, toml::Value>) -> Result<(), String> {
    match tables.iter().find(|(_, v)| !v.is_table()) {
        Some((k, _)) => Err(format!(
            "{field}{k}: unknown key (a table here configures a plant backend, as [target] does)"
        )),
        None => Ok(()),
    }
}

impl Launch {
    pub(super) fn validate(&self) -> Result<(), String> {
        let f = &self.file;
        let coordinators = f.sites.values().filter(|s| s.coordinator).count();
        if coordinators != 1 {
            return Err(format!(
                "sites: exactly one site must have coordinator = true, found {coordinators}"
            ));
        }
        if f.nodes.is_empty() {
            return Err("nodes: the launch file lists no [[nodes]]".to_string());
        }
        only_tables("", &f.tables)?;
        for (name, site) in &f.sites {
            check_endpoint(&format!("sites.{name}.launcher"), &site.launcher)?;
        }
        for (i, n) in f.nodes.iter().enumerate() {
            if let Some(first) = f.nodes[..i].iter().position(|m| m.name == n.name) {
                return Err(format!(
                    "nodes[{i}].name: {:?} is nodes[{first}]'s name too; node names are unique",
                    n.name
                ));
            }
            if !f.sites.contains_key(&n.site) {
                return Err(format!("nodes[{i}].site: no site {:?} in [sites]", n.site));
            }
            check_endpoint(&format!("nodes[{i}].listen"), &n.listen)?;
            if n.substructure == Some(0) {
                return Err(format!(
                    "nodes[{i}].substructure: substructures count from 1"
                ));
            }
            only_tables(&format!("nodes[{i}]."), &n.tables)?;
        }
        for (i, n) in f.nodes.iter().enumerate() {
            if let Some(c) = n.cpu {
                if c >= libc::CPU_SETSIZE as usize {
                    return Err(format!(
                        "nodes[{i}].cpu: a CPU number below {}, got {c}",
                        libc::CPU_SETSIZE
                    ));
                }
                if let Some((other, oc)) = f.nodes[..i]
                    .iter()
                    .filter(|m| m.listen == n.listen)
                    .find_map(|m| m.cpu.filter(|oc| *oc != c).map(|oc| (m, oc)))
                {
                    return Err(format!(
                        "nodes[{i}].cpu: {c} differs from {}'s {oc} in the same process; its nodes give one CPU",
                        other.name
                    ));
                }
            }
            if let Some(first) = f.nodes[..i].iter().find(|m| m.listen == n.listen)
                && first.site != n.site
            {
                return Err(format!(
                    "nodes[{i}].listen: {:?} is {}'s endpoint on site {:?}; nodes that share an endpoint are one process, on one site",
                    n.listen, first.name, first.site
                ));
            }
            if let Some((s, _)) = f.sites.iter().find(|(_, s)| s.launcher == n.listen) {
                return Err(format!(
                    "nodes[{i}].listen: {:?} is site {s:?}'s launcher endpoint",
                    n.listen
                ));
            }
        }
        if f.sites.len() > 1
            && let Some((what, e)) = self
                .all_endpoints()
                .into_iter()
                .find(|(_, e)| e.starts_with("unixsock-stream/"))
        {
            return Err(format!(
                "sites: {e:?} (site {what}) is a Unix socket, which reaches only its own host; a launch file of several sites needs tcp/, udp/ or tls/ endpoints"
            ));
        }
        if f.security.is_some() {
            for (what, e) in self.all_endpoints() {
                if !e.starts_with("tls/") {
                    return Err(format!(
                        "security: every endpoint must be tls/ when [security] is set; {e:?} (site {what}) is not"
                    ));
                }
            }
        }
        for (name, site) in &f.sites {
            if let Some(v) = &site.via
                && (v.is_empty() || v.contains('/'))
            {
                return Err(format!(
                    "sites.{name}.via: {v:?} is not a host such as 127.0.0.1 (the ports stay the endpoints' own)"
                ));
            }
        }
        let live = &f.live;
        if let Err(e) = super::Live::parse_addr(&live.addr) {
            return Err(format!("live.addr = {:?}: {e}", live.addr));
        }
        if !(live.rate_hz.is_finite() && live.rate_hz > 0.0) {
            return Err(format!(
                "live.rate_hz = {}: expected a positive rate [Hz]",
                live.rate_hz
            ));
        }
        if live.cert.is_some() != live.key.is_some() {
            return Err("live: give both cert and key (TLS), or neither".into());
        }
        if let Some(link) = &f.link {
            if !f.sites.values().any(|s| s.via.is_some()) {
                return Err(
                    "link: the emulated link runs in front of a site with `via`; no site has one"
                        .to_string(),
                );
            }
            for (key, v) in [
                ("delay_ms", link.delay_ms),
                ("jitter_ms", link.jitter_ms),
                ("rto_ms", link.rto_ms),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(format!("link.{key}: must be ≥ 0 [ms], got {v}"));
                }
            }
            if !(link.loss.is_finite() && (0.0..1.0).contains(&link.loss)) {
                return Err(format!(
                    "link.loss: a fraction in [0, 1), got {}",
                    link.loss
                ));
            }
        }
        if let Some([a, b]) = f.shake_table_window_s
            && !(a.is_finite() && b.is_finite() && a >= 0.0 && b > a)
        {
            return Err(format!(
                "shake_table_window_s: [start, end] in s with 0 ≤ start < end, got [{a}, {b}]"
            ));
        }
        if let Some(d) = f.duration_s
            && !(d.is_finite() && d > 0.0)
        {
            return Err(format!("duration_s: must be a positive time in s, got {d}"));
        }
        if f.realtime_priority > 99 {
            return Err(format!(
                "realtime_priority: a SCHED_FIFO priority is 1–99 (0: off), got {}",
                f.realtime_priority
            ));
        }
        if let Some(p) = f.network_priority
            && !(1..=f.realtime_priority).contains(&p)
        {
            return Err(format!(
                "network_priority: a SCHED_FIFO priority from 1 to realtime_priority ({}), got {p}",
                f.realtime_priority
            ));
        }
        for (field, v) in [
            ("startup_timeout_s", f.startup_timeout_s),
            ("input_timeout_s", f.input_timeout_s),
            ("max_lag_s", f.max_lag_s),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{field}: must be a positive time in s, got {v}"));
            }
        }
        Ok(())
    }
}

/// The link protocols this build of Zenoh carries.
const PROTOCOLS: [&str; 4] = ["tcp", "udp", "tls", "unixsock-stream"];

/// An endpoint `proto/address` of a protocol this build carries; a Unix
/// socket's address is an absolute path (every process of the site resolves
/// it alike) that fits `sockaddr_un` (107 bytes and the NUL).
fn check_endpoint(field: &str, e: &str) -> Result<(), String> {
    let bad = |why: String| {
        Err(format!(
            "{field}: {e:?} {why}; expected a Zenoh endpoint like tcp/127.0.0.1:47401 or unixsock-stream//tmp/rths-site.sock"
        ))
    };
    match e.split_once('/') {
        Some((proto, _)) if !PROTOCOLS.contains(&proto) => {
            bad(format!("has protocol {proto:?}, not one of {PROTOCOLS:?}"))
        }
        Some(("unixsock-stream", path)) if !path.starts_with('/') => {
            bad("is not an absolute socket path".to_string())
        }
        Some(("unixsock-stream", path)) if path.len() > 107 => bad(format!(
            "has a socket path of {} bytes, more than a Unix socket's 107",
            path.len()
        )),
        Some((_, address)) if !address.is_empty() => Ok(()),
        _ => bad("is not protocol/address".to_string()),
    }
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    use super::super::tests::two_site;
    use super::*;

    #[test]
    fn endpoints_name_a_protocol_of_this_build_and_unix_sockets_an_absolute_path() {
        for e in [
            "tcp/127.0.0.1:47401",
            "udp/10.0.0.1:100",
            "tls/host.lab:7447",
            "unixsock-stream//tmp/rths.sock",
        ] {
            assert_eq!(check_endpoint("f", e), Ok(()), "{e}");
        }
        let long = format!("unixsock-stream//{}", "s".repeat(107));
        for (e, why) in [
            ("47401", "is not protocol/address"),
            ("tcp/", "is not protocol/address"),
            ("quic/127.0.0.1:1", "has protocol \"quic\""),
            ("unixsock-stream/rths.sock", "not an absolute socket path"),
            (long.as_str(), "socket path of 108 bytes"),
        ] {
            let err = check_endpoint("nodes[2].listen", e).unwrap_err();
            assert!(
                err.starts_with("nodes[2].listen: ") && err.contains(why),
                "{err}"
            );
        }
    }

    #[test]
    fn a_unix_socket_in_a_file_of_several_sites_is_refused() {
        let l = two_site("");
        let mut file = l.file.clone();
        file.nodes[4].listen = "unixsock-stream//tmp/phy.sock".to_string();
        let e = Launch { file, ..l }.validate().unwrap_err();
        assert!(
            e.starts_with("sites: \"unixsock-stream//tmp/phy.sock\" (site phy)"),
            "{e}"
        );
    }

    #[test]
    fn a_via_that_is_not_a_host_is_refused() {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/two-site.toml"),
        )
        .unwrap()
        .replace(
            "launcher = \"tcp/10.77.0.2:47500\"",
            "launcher = \"tcp/10.77.0.2:47500\"\nvia = \"tcp/127.0.0.1\"",
        );
        let l = Launch {
            path: PathBuf::from("two-site.toml"),
            file: toml::from_str(&text).unwrap(),
        };
        let e = l.validate().unwrap_err();
        assert!(e.contains("sites.physical.via"), "{e}");
    }
}
