//! A node lost mid-run: a two-node Slurm cluster on this machine, the second node's slurmd in a
//! network namespace of its own (its own address on a veth pair), both nodes sharing the
//! experiment's folder. The node running a task is killed (its slurmd and every process in its
//! namespace, the task's included): Slurm marks it down, requeues the task (`--requeue`) on the
//! other node, the task takes over the run's lock (an earlier run of its own job) and resumes
//! from the run's checkpoint, and the experiment's figures equal an uninterrupted one's.
//!
//! It makes its own cluster (root, Debian's slurm-wlm and munge with munged running, `ip netns`
//! and `nsenter`); where any of that is missing it says so and skips.

mod common;

use common::{figures, ok};

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn flapai() -> Command {
    Command::new(assert_cmd::cargo::cargo_bin("flapai"))
}

fn sh(program: &str, args: &[&str]) -> Output {
    Command::new(program)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{program}: {e}"))
}

/// The cluster: its config, and what to undo when the test ends.
struct Cluster {
    conf: PathBuf,
    netns: String,
    veth: String,
    dir: PathBuf,
}

impl Cluster {
    fn cmd(&self, program: &str) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf);
        c
    }

    fn nodes(&self) -> String {
        let o = self
            .cmd("sinfo")
            .args(["-N", "-h", "-o", "%N %T"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout).into_owned()
    }

    /// Kills node n2: its slurmd and every process in its network namespace.
    fn kill_n2(&self) {
        let ns = std::fs::metadata(format!("/run/netns/{}", self.netns)).unwrap();
        use std::os::unix::fs::MetadataExt;
        let inode = ns.ino();
        for entry in std::fs::read_dir("/proc").unwrap().flatten() {
            let Some(pid) = entry
                .file_name()
                .to_str()
                .and_then(|p| p.parse::<i32>().ok())
            else {
                continue;
            };
            let here = std::fs::metadata(format!("/proc/{pid}/ns/net")).map(|m| m.ino());
            if here.is_ok_and(|i| i == inode) {
                let _ = sh("kill", &["-KILL", &pid.to_string()]);
            }
        }
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        self.kill_n2();
        for pid in ["slurmctld.pid", "slurmd-n1.pid"] {
            if let Ok(p) = std::fs::read_to_string(self.dir.join(pid)) {
                let _ = sh("kill", &[p.trim()]);
            }
        }
        let _ = sh("ip", &["link", "del", &self.veth]);
        let _ = sh("ip", &["netns", "del", &self.netns]);
    }
}

/// Starts the two-node cluster in `dir`, or says why it cannot and returns none.
fn two_nodes(dir: &Path) -> Option<Cluster> {
    let skip = |why: &str| {
        eprintln!("SKIPPED a_task_on_a_lost_node_is_requeued_and_resumes: {why}");
        None
    };
    if !is_root() {
        return skip("it needs root (network namespaces, slurmd)");
    }
    for program in ["slurmctld", "slurmd", "nsenter", "ip"] {
        if Command::new("which")
            .arg(program)
            .output()
            .map_or(true, |o| !o.status.success())
        {
            return skip(&format!("{program} is not installed"));
        }
    }
    if Command::new("pgrep")
        .args(["-x", "munged"])
        .output()
        .map_or(true, |o| !o.status.success())
    {
        return skip("munged is not running (.ci/slurm-up starts it)");
    }
    let id = std::process::id();
    let net = 10 + id % 200;
    let cluster = Cluster {
        conf: dir.join("slurm.conf"),
        netns: format!("flapai-n2-{id}"),
        veth: format!("fl{}h", id % 100_000),
        dir: dir.to_owned(),
    };
    let peer = format!("fl{}n", id % 100_000);
    let (host_ip, n2_ip) = (format!("10.78.{net}.1"), format!("10.78.{net}.2"));
    let steps: Vec<Vec<String>> = vec![
        vec!["netns".into(), "add".into(), cluster.netns.clone()],
        vec![
            "link".into(),
            "add".into(),
            cluster.veth.clone(),
            "type".into(),
            "veth".into(),
            "peer".into(),
            "name".into(),
            peer.clone(),
        ],
        vec![
            "link".into(),
            "set".into(),
            peer.clone(),
            "netns".into(),
            cluster.netns.clone(),
        ],
        vec![
            "addr".into(),
            "add".into(),
            format!("{host_ip}/24"),
            "dev".into(),
            cluster.veth.clone(),
        ],
        vec![
            "link".into(),
            "set".into(),
            cluster.veth.clone(),
            "up".into(),
        ],
    ];
    for step in &steps {
        let args: Vec<&str> = step.iter().map(String::as_str).collect();
        if !sh("ip", &args).status.success() {
            return skip(&format!(
                "`ip {}` failed: no network namespaces here",
                step.join(" ")
            ));
        }
    }
    let n2_net = format!("{n2_ip}/24");
    for inside in [
        ["addr", "add", n2_net.as_str(), "dev", peer.as_str()].as_slice(),
        &["link", "set", peer.as_str(), "up"],
        &["link", "set", "lo", "up"],
    ] {
        let args = [
            ["netns", "exec", cluster.netns.as_str(), "ip"].as_slice(),
            inside,
        ]
        .concat();
        assert!(sh("ip", &args).status.success(), "ip {args:?}");
    }
    let host = String::from_utf8_lossy(&sh("hostname", &["-s"]).stdout)
        .trim()
        .to_owned();
    let d = dir.display();
    std::fs::create_dir_all(dir.join("state")).unwrap();
    for n in ["n1", "n2"] {
        std::fs::create_dir_all(dir.join("spool").join(n)).unwrap();
    }
    let port = 7017 + (id % 50) * 2;
    std::fs::write(
        &cluster.conf,
        format!(
            "ClusterName=flapai{port}\nSlurmctldHost={host}({host_ip})\nSlurmctldPort={port}\n\
             SlurmdPort={}\nSlurmUser=root\nSlurmdUser=root\nAuthType=auth/munge\n\
             CredType=cred/munge\nStateSaveLocation={d}/state\nSlurmdSpoolDir={d}/spool/%n\n\
             SlurmctldPidFile={d}/slurmctld.pid\nSlurmdPidFile={d}/slurmd-%n.pid\n\
             SlurmctldLogFile={d}/slurmctld.log\nSlurmdLogFile={d}/slurmd-%n.log\n\
             ProctrackType=proctrack/linuxproc\nTaskPlugin=task/none\n\
             JobAcctGatherType=jobacct_gather/none\nAccountingStorageType=accounting_storage/none\n\
             SelectType=select/cons_tres\nSelectTypeParameters=CR_CPU\nSchedulerType=sched/backfill\n\
             SchedulerParameters=sched_interval=2,bf_interval=2\nMpiDefault=none\nReturnToService=2\n\
             SlurmdTimeout=10\nMessageTimeout=10\nKillWait=5\nMinJobAge=30\n\
             NodeName=n1 NodeHostname={host} NodeAddr={host_ip} CPUs=2 State=UNKNOWN\n\
             NodeName=n2 NodeHostname={host} NodeAddr={n2_ip} CPUs=2 State=UNKNOWN\n\
             PartitionName=two Nodes=n1,n2 Default=YES MaxTime=INFINITE State=UP\n",
            port + 1
        ),
    )
    .unwrap();
    let conf = cluster.conf.to_str().unwrap();
    assert!(sh("slurmctld", &["-c", "-f", conf]).status.success());
    assert!(sh("slurmd", &["-f", conf, "-N", "n1"]).status.success());
    let netns = format!("--net=/run/netns/{}", cluster.netns);
    assert!(
        sh("nsenter", &[&netns, "slurmd", "-f", conf, "-N", "n2"])
            .status
            .success()
    );
    let start = Instant::now();
    while cluster.nodes().matches("idle").count() < 2 {
        if start.elapsed() > Duration::from_secs(60) {
            return skip(&format!(
                "the two nodes did not come up: {}",
                cluster.nodes()
            ));
        }
        std::thread::sleep(Duration::from_millis(500));
    }
    Some(cluster)
}

/// Whether this process runs as root.
fn is_root() -> bool {
    String::from_utf8_lossy(&sh("id", &["-u"]).stdout).trim() == "0"
}

#[test]
fn a_task_on_a_lost_node_is_requeued_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let Some(cluster) = two_nodes(&tmp.path().join("cluster")) else {
        return;
    };
    let plan = |out: &Path| {
        let mut c = flapai();
        c.args(["experiment", "seeds", "--preset", "paper", "--seeds", "2"])
            .args(["--episodes", "10000", "--out"])
            .arg(out);
        c
    };
    let tail = ["--", "--checkpoint-every=500"];
    let reference = tmp.path().join("reference");
    ok(&plan(&reference).args(tail).output().unwrap());
    let out = tmp.path().join("slurm");
    // Each task takes a node's two CPUs: one runs on each node.
    let submit = |extra: &[&str]| {
        let mut c = plan(&out);
        c.env("SLURM_CONF", &cluster.conf)
            .args(["--executor", "slurm", "--cpus-per-task", "2"])
            .args(extra)
            .args(tail);
        c.output().unwrap()
    };
    let text = ok(&submit(&[]));
    let job = text
        .split("Slurm job array ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .unwrap_or_else(|| panic!("{text}"))
        .to_owned();
    // The task on n2, once its run is past its first checkpoint.
    let start = Instant::now();
    let on_n2 = loop {
        let o = cluster
            .cmd("squeue")
            .args(["-h", "-o", "%i %N %T", "-j", &job])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        let running = text
            .lines()
            .find(|l| l.contains(" n2 RUNNING"))
            .and_then(|l| l.split_whitespace().next())
            .map(str::to_owned);
        if let Some(id) = running {
            let k: u64 = id.rsplit('_').next().unwrap().parse().unwrap();
            let metrics = out.join(format!("seed-{k}/metrics.csv"));
            let rows = std::fs::read_to_string(&metrics).map_or(0, |t| t.lines().count());
            if rows > 700 {
                break id;
            }
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no task past a checkpoint on n2: {text}"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    cluster.kill_n2();
    // Down within SlurmdTimeout, the task requeued: let it start at once (a requeued job waits
    // about two minutes for its begin time).
    let start = Instant::now();
    loop {
        let o = cluster
            .cmd("squeue")
            .args(["-h", "-o", "%T %r", "-j", &on_n2])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        if text.contains("PENDING") {
            if text.contains("BeginTime") {
                let o = cluster
                    .cmd("scontrol")
                    .args(["update", &format!("JobId={on_n2}"), "StartTime=now"])
                    .output()
                    .unwrap();
                assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            }
            break;
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "task {on_n2} was not requeued: {text}; nodes: {}",
            cluster.nodes()
        );
        std::thread::sleep(Duration::from_millis(500));
    }
    // The same command submits nothing (the task is queued again) and waits for the report.
    let text = ok(&submit(&["--wait"]));
    assert!(text.contains("nothing to submit"), "{text}");
    assert!(text.contains("over 2 seeds"), "{text}");
    assert!(cluster.nodes().contains("n2 down"), "{}", cluster.nodes());
    assert_eq!(figures(&out, 2), figures(&reference, 2));
    let logs: String = std::fs::read_dir(out.join("logs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.to_string_lossy().contains(&format!("slurm-{on_n2}")))
        .map(|p| std::fs::read_to_string(p).unwrap())
        .collect();
    assert!(logs.contains("an earlier run of this Slurm job"), "{logs}");
}
