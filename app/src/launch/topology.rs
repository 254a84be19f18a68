//! Which nodes form a process, and which process dials which: the
//! deployment's topology as the launch file gives it.

use super::{Launch, NodeEntry};

/// The name of a process (its nodes, as [`Launch::processes`] gives them):
/// its nodes in file order joined by `+` (`actuator+plant`), or the node's
/// own name. Its log file and, with `[security]`, its certificate are named
/// so.
pub fn process_label(nodes: &[&NodeEntry]) -> String {
    let names: Vec<&str> = nodes.iter().map(|n| n.name.as_str()).collect();
    names.join("+")
}

impl Launch {
    /// The processes of `site`, each as its nodes (in file order), in the
    /// order of their first node.
    pub fn processes(&self, site: &str) -> Vec<Vec<&NodeEntry>> {
        let mut procs = self.all_processes();
        procs.retain(|p| p[0].site == site);
        procs
    }

    /// Every process of the deployment, as [`Launch::processes`].
    pub fn all_processes(&self) -> Vec<Vec<&NodeEntry>> {
        let mut procs: Vec<Vec<&NodeEntry>> = Vec::new();
        for n in &self.file.nodes {
            match procs.iter_mut().find(|p| p[0].listen == n.listen) {
                Some(p) => p.push(n),
                None => procs.push(vec![n]),
            }
        }
        procs
    }

    /// The nodes of the process `node` runs in: those that share its listen
    /// endpoint, in file order.
    pub fn process_of(&self, node: &NodeEntry) -> Vec<&NodeEntry> {
        self.file
            .nodes
            .iter()
            .filter(|n| n.listen == node.listen)
            .collect()
    }

    /// The name of the process `node` runs in ([`process_label`]).
    pub fn process_name(&self, node: &NodeEntry) -> String {
        process_label(&self.process_of(node))
    }

    /// Every endpoint of the deployment with its site, once each: node
    /// processes' listeners and site launchers.
    pub fn all_endpoints(&self) -> Vec<(&str, &str)> {
        let nodes = self
            .file
            .nodes
            .iter()
            .enumerate()
            .filter(|(i, n)| !self.file.nodes[..*i].iter().any(|m| m.listen == n.listen))
            .map(|(_, n)| (n.site.as_str(), n.listen.as_str()));
        let launchers = self
            .file
            .sites
            .iter()
            .map(|(n, s)| (n.as_str(), s.launcher.as_str()));
        nodes.chain(launchers).collect()
    }

    /// The endpoints a process of `site` listening on `own` connects to. Each
    /// pair of processes is joined by one connection that one side opens: a
    /// site with `via` opens its cross-site ones (to the other sites'
    /// endpoints at its `via` host); otherwise the process whose endpoint
    /// sorts first opens it. Two peers dialling each other at once would make
    /// Zenoh drop one of the two links, and samples in flight with it; with
    /// one link, a relay on the path also sees all of their traffic.
    pub fn connect_endpoints(&self, site: &str, own: &str) -> Vec<String> {
        let via = |s: &str| self.file.sites.get(s).and_then(|s| s.via.as_deref());
        self.all_endpoints()
            .into_iter()
            .filter(|(_, e)| *e != own)
            .filter_map(|(s, e)| match (s == site, via(site), via(s)) {
                (false, Some(host), _) => Some(with_host(e, host)),
                (false, None, Some(_)) => None,
                _ => (e > own).then(|| e.to_string()),
            })
            .collect()
    }
}

/// `proto/host:port[#opts]` with another host.
fn with_host(endpoint: &str, host: &str) -> String {
    let Some((proto, rest)) = endpoint.split_once('/') else {
        return endpoint.to_string();
    };
    match rest.rfind(':') {
        Some(i) => format!("{proto}/{host}{}", &rest[i..]),
        None => endpoint.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::super::tests::two_site;
    use super::*;

    #[test]
    fn without_via_each_pair_is_connected_once() {
        let l = two_site("");
        let ends: Vec<String> = l
            .all_endpoints()
            .iter()
            .map(|(_, e)| e.to_string())
            .collect();
        let mut pairs = std::collections::BTreeSet::new();
        for (site, own) in l.all_endpoints() {
            for e in l.connect_endpoints(site, own) {
                assert!(ends.contains(&e), "{e}");
                assert!(pairs.insert((own.to_string(), e.clone())));
                assert!(
                    !pairs.contains(&(e, own.to_string())),
                    "a pair dials both ways"
                );
            }
        }
        assert_eq!(
            pairs.len(),
            8 * 7 / 2,
            "every pair of the 8 processes, once"
        );
    }

    #[test]
    fn via_routes_one_sites_cross_site_connections_and_the_other_site_waits() {
        let l = two_site("via = \"127.0.0.1\"");
        let mut c = l.connect_endpoints("phy", "udp/10.0.0.2:200");
        c.sort();
        assert_eq!(
            c,
            [
                "udp/10.0.0.2:201",
                "udp/10.0.0.2:202",
                "udp/127.0.0.1:100",
                "udp/127.0.0.1:101",
                "udp/127.0.0.1:102",
                "udp/127.0.0.1:103",
                "udp/127.0.0.1:104",
            ]
        );
        // The numerical site reaches only its own processes.
        let c = l.connect_endpoints("num", "udp/10.0.0.1:100");
        assert_eq!(c.len(), 4);
        assert!(l.connect_endpoints("num", "udp/10.0.0.1:104").is_empty());
        assert!(c.iter().all(|e| e.starts_with("udp/10.0.0.1:")));
    }

    #[test]
    fn nodes_sharing_an_endpoint_are_one_process_connected_once() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../launch/all-simulated-by-site.toml");
        let l = Launch::load(&path).unwrap();
        let procs: Vec<Vec<&str>> = l
            .processes("local")
            .iter()
            .map(|p| p.iter().map(|n| n.name.as_str()).collect())
            .collect();
        assert_eq!(
            procs,
            [
                vec!["ground-motion", "numerical", "damper", "logger"],
                vec!["actuator", "plant"]
            ]
        );
        // The launcher and two node processes: three endpoints, three links.
        let ends = l.all_endpoints();
        assert_eq!(ends.len(), 3, "{ends:?}");
        let links: usize = ends
            .iter()
            .map(|(site, own)| l.connect_endpoints(site, own).len())
            .sum();
        assert_eq!(links, 3);
    }
}
