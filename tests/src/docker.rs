//! The compose deployment (`docker/compose.yaml`) for the Docker tests and
//! the bench: the images built once per test process, and a [`Deployment`]
//! whose containers, networks and subnets carry a per-test prefix and are
//! removed when it is dropped, even when the test fails.

use std::{
    path::{Path, PathBuf},
    process::{Command, Output, Stdio},
    sync::OnceLock,
    time::{Duration, Instant},
};

use crate::{root, tmp};

/// The image `docker/build` tags: `rths:<workspace version>`.
pub fn image() -> String {
    format!("rths:{}", env!("CARGO_PKG_VERSION"))
}

/// The image of the rogue peer (`rths-rogue`, static, FROM scratch).
pub fn rogue_image() -> String {
    format!("rths-rogue:{}", env!("CARGO_PKG_VERSION"))
}

/// Runs `program args`; its output. A missing program fails with `why`.
fn run(program: &str, args: &[&str], why: &str) -> Output {
    Command::new(program)
        .args(args)
        .current_dir(root())
        .output()
        .unwrap_or_else(|e| panic!("{program} {}: {e}: {why}", args.join(" ")))
}

/// The output as text, stdout then stderr.
pub fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr)
}

/// The engine answers and docker-compose is installed; otherwise the test
/// fails saying so (a machine without Docker must not pass these tests).
pub fn require_engine() {
    let need = "the Docker tests need a running Docker engine and docker-compose \
                (Debian's docker.io and docker-compose)";
    let info = run("docker", &["info", "--format", "{{.ServerVersion}}"], need);
    assert!(
        info.status.success(),
        "{need}: `docker info` failed: {}",
        text(&info)
    );
    let compose = run("docker-compose", &["version", "--short"], need);
    assert!(compose.status.success(), "{need}: {}", text(&compose));
}

/// Whether the ELF executable at `path` is linked statically (it has no
/// program interpreter, PT_INTERP), as an image FROM scratch needs.
pub fn is_static(path: &Path) -> bool {
    let Ok(b) = std::fs::read(path) else {
        return false;
    };
    let u = |at: usize, n: usize| -> usize {
        b.get(at..at + n)
            .map_or(0, |s| s.iter().rev().fold(0, |v, x| v << 8 | *x as usize))
    };
    if b.get(..5) != Some(b"\x7fELF\x02") {
        return false;
    }
    let (phoff, phentsize, phnum) = (u(0x20, 8), u(0x36, 2), u(0x38, 2));
    (0..phnum).all(|i| u(phoff + i * phentsize, 4) != 3)
}

/// Builds the images once per test process: `rths:<version>` by
/// `docker/build`, and the rogue's. When the suite was built statically
/// (`.ci/run` builds it so: `--target` with `crt-static`), the images hold
/// the very binaries the suite built, `rths` and `rogue`; otherwise
/// `docker/build` builds the release binary, as the README runs it.
pub fn images(rogue: &Path) {
    static BUILT: OnceLock<Result<(), String>> = OnceLock::new();
    let r = BUILT.get_or_init(|| {
        require_engine();
        let t = Instant::now();
        let mut build = Command::new(root().join("docker/build"));
        let exe = std::env::current_exe().map_err(|e| e.to_string())?;
        let rths = exe.parent().and_then(Path::parent).map(|d| d.join("rths"));
        let suite = rths.as_deref().is_some_and(is_static) && is_static(rogue);
        if let (true, Some(rths)) = (suite, &rths) {
            build.env("RTHS_BINARY", rths);
        }
        let o = build
            .current_dir(root())
            .output()
            .map_err(|e| format!("docker/build: {e}"))?;
        if !o.status.success() {
            return Err(format!("docker/build failed: {}", text(&o)));
        }
        println!(
            "{} ({:.0} s)",
            String::from_utf8_lossy(&o.stdout).trim(),
            t.elapsed().as_secs_f64()
        );
        let rogue = if suite {
            rogue.to_path_buf()
        } else {
            build_rogue()?
        };
        rogue_image_from(&rogue)
    });
    if let Err(e) = r {
        panic!("{e}");
    }
}

/// `rths-rogue` linked statically like `rths` (release); its path.
fn build_rogue() -> Result<PathBuf, String> {
    let triple = "x86_64-unknown-linux-gnu";
    let o = Command::new("cargo")
        .args(["build", "--release", "--locked", "--target", triple])
        .args(["-p", "rths-tests", "--bin", "rths-rogue"])
        .env("RUSTFLAGS", "-C target-feature=+crt-static")
        .current_dir(root())
        .output()
        .map_err(|e| format!("cargo build rths-rogue: {e}"))?;
    if !o.status.success() {
        return Err(format!("cargo build rths-rogue: {}", text(&o)));
    }
    Ok(root().join(format!("target/{triple}/release/rths-rogue")))
}

/// The rogue's image: the static binary `bin` FROM scratch.
fn rogue_image_from(bin: &Path) -> Result<(), String> {
    let ctx = tmp("rogue-image");
    std::fs::copy(bin, ctx.join("rths-rogue")).map_err(|e| format!("copy rths-rogue: {e}"))?;
    std::fs::create_dir_all(ctx.join("tmp")).map_err(|e| e.to_string())?;
    std::fs::write(
        ctx.join("Dockerfile"),
        "FROM scratch\nCOPY tmp /tmp\nCOPY rths-rogue /rths-rogue\nENTRYPOINT [\"/rths-rogue\"]\n",
    )
    .map_err(|e| e.to_string())?;
    let o = run(
        "docker",
        &[
            "build",
            "--quiet",
            "-t",
            &rogue_image(),
            ctx.to_str().unwrap_or("."),
        ],
        "docker build",
    );
    if !o.status.success() {
        return Err(format!("docker build {}: {}", rogue_image(), text(&o)));
    }
    Ok(())
}

/// The uid and gid that docker/build wrote to docker/.env, which the
/// compose files run the containers as.
pub fn run_as() -> (u32, u32) {
    let env = std::fs::read_to_string(root().join("docker/.env"))
        .expect("docker/.env (docker/build writes it)");
    let id = |key: &str| -> u32 {
        env.lines()
            .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
            .and_then(|v| v.trim().parse().ok())
            .unwrap_or_else(|| panic!("docker/.env has no {key}: {env}"))
    };
    (id("RTHS_UID"), id("RTHS_GID"))
}

/// Whether this kernel budgets realtime threads per cgroup (cgroup v1 with
/// `cpu.rt_runtime_us`, as here): then a container's SCHED_FIFO needs a
/// budget of its own (RTHS_CPU_RT_RUNTIME) out of Docker's parent cgroup's,
/// which this gives 950 ms/s if it has less, as `dockerd
/// --cpu-rt-runtime=950000` would.
pub fn realtime_budget() -> bool {
    let parent = Path::new("/sys/fs/cgroup/cpu/docker/cpu.rt_runtime_us");
    if !Path::new("/sys/fs/cgroup/cpu/cpu.rt_runtime_us").exists() {
        return false;
    }
    let have: u64 = std::fs::read_to_string(parent)
        .ok()
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or(0);
    if have < 950_000 {
        // Docker makes its parent cgroup with its first container; made
        // here first, it is the one Docker then uses.
        if let Some(dir) = parent.parent() {
            std::fs::create_dir_all(dir)
                .unwrap_or_else(|e| panic!("{}: {e} (needs root)", dir.display()));
        }
        std::fs::write(parent, "950000")
            .unwrap_or_else(|e| panic!("{}: {e} (needs root)", parent.display()));
    }
    true
}

/// The process `pid` and its descendants (host pids).
pub fn process_tree(pid: u32) -> Vec<u32> {
    let mut all = vec![pid];
    let mut i = 0;
    while i < all.len() {
        let p = all[i];
        let tasks = std::fs::read_dir(format!("/proc/{p}/task"))
            .into_iter()
            .flatten();
        for t in tasks.filter_map(Result::ok) {
            let children = std::fs::read_to_string(t.path().join("children")).unwrap_or_default();
            all.extend(
                children
                    .split_whitespace()
                    .filter_map(|c| c.parse::<u32>().ok()),
            );
        }
        i += 1;
    }
    all
}

/// The highest SCHED_FIFO priority among the threads of process `pid`, as
/// the kernel reports them (policy and realtime priority: fields 41 and 40
/// of `/proc/<pid>/task/<tid>/stat`); `None` if none runs SCHED_FIFO.
pub fn fifo_priority(pid: u32) -> Option<u32> {
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).ok()?;
    tasks
        .filter_map(Result::ok)
        .filter_map(|t| {
            let stat = std::fs::read_to_string(t.path().join("stat")).ok()?;
            // Fields after the command name, which may hold spaces, in
            // parentheses; the first is field 3 (state).
            let rest: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
            let (policy, prio): (u32, u32) =
                (rest.get(38)?.parse().ok()?, rest.get(37)?.parse().ok()?);
            (policy == 1).then_some(prio)
        })
        .max()
}

/// The real uid of process `pid` (`Uid:` of `/proc/<pid>/status`); `None`
/// once it has exited.
pub fn process_uid(pid: u32) -> Option<u32> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("Uid:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// The certificates `docker/make-certs` makes, in `dir`, for the sites at
/// `ips` (and, with `names`, for those processes instead of the shipped
/// deployment's).
pub fn make_certs(dir: &Path, ips: &[String], names: Option<&str>) {
    let mut c = Command::new(root().join("docker/make-certs"));
    c.arg(dir).args(ips);
    if let Some(n) = names {
        c.env("RTHS_CERT_NAMES", n);
    }
    let o = c
        .output()
        .expect("docker/make-certs (needs openssl: .ci/run installs it)");
    assert!(o.status.success(), "docker/make-certs: {}", text(&o));
}

/// The two-site deployment `file` (`docker/deployment.toml`,
/// `docker/wan.toml`) with the networks' first three octets `wan` and
/// `lab`, the model `model` (a path in the containers) and `(from, to)`
/// edits, as the image's paths need from a file outside `/rths/docker`.
pub fn deployment_variant(
    file: &str,
    wan: &str,
    lab: &str,
    model: &str,
    edits: &[(&str, &str)],
) -> String {
    let mut t = std::fs::read_to_string(root().join(file))
        .unwrap_or_else(|e| panic!("{file}: {e}"))
        .replace("10.78.0.", &format!("{wan}."))
        .replace("10.79.0.", &format!("{lab}."))
        .replace(
            "model = \"../configs/models/rths-sa.toml\"",
            &format!("model = {model:?}"),
        )
        .replace("\"../configs/", "\"/rths/configs/");
    for (from, to) in edits {
        assert!(t.contains(from), "{file} has no {from:?}");
        t = t.replace(from, to);
    }
    t
}

/// A two-site launch file of `docker/` and its processes' certificate
/// names (`None`: docker/make-certs' default, the shipped deployment's).
struct Source {
    file: &'static str,
    cert_names: Option<&'static str>,
}

/// Where a deployment's parts are: its compose project and folder, its
/// networks' first three octets, its compose file, its launch file (in
/// `<dir>/test`) and the services that mount that folder.
struct Layout {
    project: String,
    dir: PathBuf,
    wan: String,
    lab: String,
    file: &'static str,
    launch: &'static str,
    services: &'static [&'static str],
}

/// The compose deployment of one test: project `rths-it-<pid>-<tag>`, its
/// own subnets, out folder and certificates, and the test's launch file
/// mounted at `/test`. Dropping it takes everything down.
pub struct Deployment {
    pub project: String,
    pub dir: PathBuf,
    /// The networks' first three octets.
    pub wan: String,
    pub lab: String,
    pub run: String,
    /// The uid and gid the containers run as (docker/.env).
    pub user: (u32, u32),
    /// The compose file (docker/compose.yaml or docker/three-site.yaml).
    file: PathBuf,
    env: Vec<(String, String)>,
    /// Containers started outside compose (the rogue), removed on drop.
    extra: std::cell::RefCell<Vec<String>>,
}

impl Deployment {
    /// A deployment named after `tag` (unique per test) running `mode`
    /// (the images built first: [`images`])
    /// for `duration_s`, with the deployment file's `(from, to)` `edits`
    /// and `model` (`None`: the shipped RTHS model; else the model file's
    /// text with `rate_hz = 5000.0` replaced by `rate_hz`).
    pub fn new(
        tag: u8,
        name: &str,
        mode: &str,
        duration_s: f64,
        rate_hz: Option<f64>,
        edits: &[(&str, &str)],
    ) -> Self {
        let shipped = Source {
            file: "docker/deployment.toml",
            cert_names: None,
        };
        Self::two_site(shipped, tag, name, mode, duration_s, rate_hz, edits)
    }

    /// `docker/wan.toml` (the WAN coupling, realtime) on the same three
    /// containers, at `rate_hz`, as [`Deployment::new`] makes the shipped one.
    pub fn wan(tag: u8, name: &str, duration_s: f64, rate_hz: f64) -> Self {
        let wan = Source {
            file: "docker/wan.toml",
            cert_names: Some(
                "ground-motion+numerical+damper+wan-numerical-1+logger \
                 wan-physical-1+actuator+plant+logger-physical \
                 launcher-numerical launcher-physical",
            ),
        };
        Self::two_site(wan, tag, name, "realtime", duration_s, Some(rate_hz), &[])
    }

    /// The two-site deployment of `source` on `docker/compose.yaml`.
    fn two_site(
        source: Source,
        tag: u8,
        name: &str,
        mode: &str,
        duration_s: f64,
        rate_hz: Option<f64>,
        edits: &[(&str, &str)],
    ) -> Self {
        let Source { file, cert_names } = source;
        let pid = std::process::id();
        let project = format!("rths-it-{pid}-{tag}");
        let dir = tmp(&format!("docker-{name}"));
        let wan = format!("10.{}.{tag}", 180 + pid % 40);
        let lab = format!("10.{}.{tag}", 230 + pid % 20);
        let test = dir.join("test");
        std::fs::create_dir_all(&test).expect("test dir");
        std::fs::create_dir_all(dir.join("out")).expect("out dir");
        let model = match rate_hz {
            None => "/rths/configs/models/rths-sa.toml".to_string(),
            Some(r) => {
                let m = std::fs::read_to_string(root().join("configs/models/rths-sa.toml"))
                    .expect("model")
                    .replace("\"../structures/", "\"/rths/configs/structures/")
                    .replace("rate_hz = 5000.0", &format!("rate_hz = {r:.1}"));
                std::fs::write(test.join("model.toml"), m).expect("model variant");
                "/test/model.toml".to_string()
            }
        };
        std::fs::write(
            test.join("deployment.toml"),
            deployment_variant(file, &wan, &lab, &model, edits),
        )
        .expect("launch variant");
        make_certs(
            &dir.join("certs"),
            &[format!("{wan}.10"), format!("{wan}.20")],
            cert_names,
        );
        Self::assemble(
            Layout {
                project,
                dir,
                wan,
                lab,
                file: "docker/compose.yaml",
                launch: "deployment.toml",
                services: &["numerical", "physical", "target"],
            },
            mode,
            duration_s,
            tag,
            &[],
        )
    }

    /// The deployment of `layout` (its launch file already in
    /// `<dir>/test`): the override mounting that folder at `/test` in each
    /// service, the environment the compose file reads (with `extra`), and
    /// whatever an earlier, killed run of this process left taken down.
    fn assemble(
        layout: Layout,
        mode: &str,
        duration_s: f64,
        tag: u8,
        extra: &[(&str, String)],
    ) -> Self {
        let Layout {
            project,
            dir,
            wan,
            lab,
            file,
            launch,
            services,
        } = layout;
        let mount = format!("      - {}:/test:ro\n", dir.join("test").display());
        let services: String = services
            .iter()
            .map(|s| format!("  {s}:\n    volumes:\n{mount}"))
            .collect();
        std::fs::write(
            dir.join("override.yaml"),
            format!("version: \"2.4\"\nservices:\n{services}"),
        )
        .expect("override");
        let run = format!("dk{}-{tag}", std::process::id());
        // The containers run as the user docker/build chose; what they write
        // goes where that user may write.
        let user = run_as();
        let out = dir.join("out");
        std::os::unix::fs::chown(&out, Some(user.0), Some(user.1))
            .unwrap_or_else(|e| panic!("chown {}: {e}", out.display()));
        let mut env: Vec<(String, String)> = [
            ("RTHS_IMAGE", image()),
            ("RTHS_RUN", run.clone()),
            ("RTHS_MODE", mode.to_string()),
            ("RTHS_DURATION", format!("{duration_s}")),
            ("RTHS_LAUNCH", format!("/test/{launch}")),
            ("RTHS_OUT", dir.join("out").display().to_string()),
            ("RTHS_CERTS", dir.join("certs").display().to_string()),
            ("RTHS_WAN", wan.clone()),
            ("RTHS_LAB", lab.clone()),
        ]
        .map(|(k, v)| (k.to_string(), v))
        .to_vec();
        env.extend(extra.iter().map(|(k, v)| (k.to_string(), v.clone())));
        let d = Deployment {
            project,
            dir,
            wan,
            lab,
            run,
            user,
            file: root().join(file),
            env,
            extra: Default::default(),
        };
        // Whatever an earlier, killed run of this process id left behind.
        d.down();
        d
    }

    /// `docker/three-site.yaml`'s five containers (the numerical site, two
    /// labs, each lab's target) as one test's deployment, as
    /// [`Deployment::new`] makes the two-site one.
    pub fn three_site(tag: u8, name: &str, mode: &str, duration_s: f64) -> Self {
        let pid = std::process::id();
        let project = format!("rths-it-{pid}-{tag}");
        let dir = tmp(&format!("docker-{name}"));
        let wan = format!("10.{}.{tag}", 180 + pid % 40);
        let lab = format!("10.{}.{tag}", 230 + pid % 20);
        let lab2 = format!("10.{}.{tag}", 160 + pid % 20);
        let test = dir.join("test");
        std::fs::create_dir_all(&test).expect("test dir");
        std::fs::create_dir_all(dir.join("out")).expect("out dir");
        let deployment = std::fs::read_to_string(root().join("docker/three-site.toml"))
            .expect("docker/three-site.toml")
            .replace("10.78.0.", &format!("{wan}."))
            .replace("10.79.0.", &format!("{lab}."))
            .replace("10.80.0.", &format!("{lab2}."))
            .replace("\"../configs/", "\"/rths/configs/");
        std::fs::write(test.join("three-site.toml"), deployment).expect("launch variant");
        make_certs(
            &dir.join("certs"),
            &[
                format!("{wan}.10"),
                format!("{wan}.21"),
                format!("{wan}.22"),
            ],
            Some(
                "ground-motion+numerical+damper+logger actuator-lab1+plant-lab1 \
                 actuator-lab2+plant-lab2 launcher-numerical launcher-lab1 launcher-lab2",
            ),
        );
        Self::assemble(
            Layout {
                project,
                dir,
                wan,
                lab,
                file: "docker/three-site.yaml",
                launch: "three-site.toml",
                services: &["numerical", "lab1", "lab2", "target1", "target2"],
            },
            mode,
            duration_s,
            tag,
            &[("RTHS_LAB2", lab2)],
        )
    }

    /// The deployment with `key=value` added to the environment the
    /// compose file reads.
    pub fn with_env(mut self, key: &str, value: &str) -> Self {
        self.env.push((key.to_string(), value.to_string()));
        self
    }

    /// The host's process id of `service`'s container's first process.
    pub fn host_pid(&self, service: &str) -> u32 {
        let pid = self.inspect(&self.container(service), "{{.State.Pid}}");
        pid.parse()
            .unwrap_or_else(|_| panic!("{service}: no process ({pid:?})"))
    }

    /// Takes `service`'s interface on the network `name` down inside its
    /// container, as a pulled cable: its address stays, so what its own
    /// processes say to each other still arrives, and nothing crosses.
    pub fn cut(&self, service: &str, name: &str, address: &str) {
        let pid = self.host_pid(service).to_string();
        let ns = |args: &[&str]| {
            let o = run(
                "nsenter",
                &[&["-t", &pid, "-n", "ip"], args].concat(),
                "util-linux's nsenter and iproute2",
            );
            assert!(o.status.success(), "nsenter {args:?}: {}", text(&o));
            String::from_utf8_lossy(&o.stdout).to_string()
        };
        let addrs = ns(&["-o", "-4", "addr", "show"]);
        let dev = addrs
            .lines()
            .find(|l| l.contains(&format!(" {address}/")))
            .and_then(|l| l.split_whitespace().nth(1))
            .unwrap_or_else(|| panic!("{service} has no {address} on {name}: {addrs}"));
        ns(&["link", "set", "dev", dev, "down"]);
    }

    /// `docker-compose -p <project> -f <compose file> -f override …`.
    pub fn compose(&self, args: &[&str]) -> Output {
        Command::new("docker-compose")
            .args(["-p", &self.project, "-f"])
            .arg(&self.file)
            .arg("-f")
            .arg(self.dir.join("override.yaml"))
            .args(args)
            .envs(self.env.iter().map(|(k, v)| (k, v)))
            .current_dir(root())
            .stdin(Stdio::null())
            .output()
            .expect("docker-compose")
    }

    /// `up` in the foreground, as the README runs it: returns when every
    /// container has exited.
    pub fn up(&self) -> Output {
        self.compose(&["up", "--no-color"])
    }

    /// `up -d`: the containers run while the test acts on them.
    pub fn up_detached(&self) {
        let o = self.compose(&["up", "-d", "--no-color"]);
        assert!(o.status.success(), "up -d: {}", text(&o));
    }

    /// The container of `service` (compose 1.29 names it so).
    pub fn container(&self, service: &str) -> String {
        format!("{}_{service}_1", self.project)
    }

    /// The network `name` (wan, lab).
    pub fn network(&self, name: &str) -> String {
        format!("{}_{name}", self.project)
    }

    /// `docker <args>`; its output.
    pub fn docker(&self, args: &[&str]) -> Output {
        run("docker", args, "docker")
    }

    /// `docker inspect -f <format> <container>`, trimmed.
    pub fn inspect(&self, container: &str, format: &str) -> String {
        let o = self.docker(&["inspect", "-f", format, container]);
        String::from_utf8_lossy(&o.stdout).trim().to_string()
    }

    /// The exit code of `service`'s container once it has exited, waiting
    /// up to `timeout`; `None` if it still runs.
    pub fn wait_exit(&self, service: &str, timeout: Duration) -> Option<i32> {
        let c = self.container(service);
        let t = Instant::now();
        while t.elapsed() < timeout {
            if self.inspect(&c, "{{.State.Running}}") == "false" {
                return self.inspect(&c, "{{.State.ExitCode}}").parse().ok();
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }

    /// What `service`'s container printed.
    pub fn logs(&self, service: &str) -> String {
        text(&self.docker(&["logs", &self.container(service)]))
    }

    /// Waits until the numerical site has started the run (it prints its
    /// plan when the start is sent), up to `timeout`.
    pub fn wait_started(&self, timeout: Duration) {
        let t = Instant::now();
        while t.elapsed() < timeout {
            if self
                .logs("numerical")
                .contains(&format!("rths launch: run {}", self.run))
            {
                return;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        panic!(
            "the run did not start within {timeout:?}:\n{}\n{}",
            self.logs("numerical"),
            self.logs("physical")
        );
    }

    /// The host folder mounted at `/out`.
    pub fn out(&self) -> PathBuf {
        self.dir.join("out")
    }

    /// Registers a container started by hand, to be removed on drop.
    pub fn adopt(&self, container: &str) {
        self.extra.borrow_mut().push(container.to_string());
    }

    fn down(&self) {
        for c in self.extra.borrow().iter() {
            let _ = run("docker", &["rm", "-f", c], "docker");
        }
        let o = self.compose(&["down", "-v", "--remove-orphans", "-t", "1"]);
        if !o.status.success() {
            eprintln!("docker-compose down {}: {}", self.project, text(&o));
        }
    }
}

impl Drop for Deployment {
    fn drop(&mut self) {
        self.down();
    }
}
