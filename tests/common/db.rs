//! The database a test runs on. SQLite files by default; with `HEATFLEX_TEST_DB=postgres` the
//! same tests run on PostgreSQL: a throw-away cluster on 127.0.0.1, made for this test process
//! from the distribution's binaries (`initdb`, `pg_ctl`; as the `postgres` user when the tests
//! run as root, since PostgreSQL refuses to run as root), and one database per SQLite path a test
//! names, so that a test which restarts its server on "the same file" gets the same database. A
//! watchdog stops the cluster and removes it when the test process ends, whichever way it ends.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

use heatflex::store::{Backend, DatabaseUrl};
use sha2::{Digest, Sha256};

/// The backend the black-box tests run on (`HEATFLEX_TEST_DB`: `sqlite`, the default, or
/// `postgres`).
pub fn test_backend() -> Backend {
    match std::env::var("HEATFLEX_TEST_DB").as_deref() {
        Ok("postgres") => Backend::Postgres,
        Ok("sqlite") | Err(_) => Backend::Sqlite,
        Ok(other) => panic!("HEATFLEX_TEST_DB={other}: sqlite or postgres"),
    }
}

/// The test's database for `sqlite_file`: the file itself, or on PostgreSQL a database of the
/// test cluster named after the file's path (made on first use).
pub fn database(sqlite_file: &Path) -> DatabaseUrl {
    match test_backend() {
        Backend::Sqlite => DatabaseUrl::sqlite(sqlite_file),
        Backend::Postgres => postgres_database(&format!(
            "t_{}",
            &hex(&Sha256::digest(sqlite_file.as_os_str().as_encoded_bytes()))[..20]
        )),
    }
}

/// A database of the test cluster (made if missing), whatever `HEATFLEX_TEST_DB` says: for the
/// tests that are about PostgreSQL itself.
pub fn postgres_database(name: &str) -> DatabaseUrl {
    let cluster = cluster();
    let url = format!("postgres://postgres@127.0.0.1:{}/{name}", cluster.port);
    let exists = cluster.psql(&format!(
        "SELECT 1 FROM pg_database WHERE datname = '{name}'"
    ));
    if exists.trim() != "1" {
        cluster.psql(&format!("CREATE DATABASE {name}"));
    }
    url.parse().unwrap()
}

/// The text `--db` takes for a database.
pub fn db_arg(db: &DatabaseUrl) -> String {
    match db {
        DatabaseUrl::Sqlite(path) => path.display().to_string(),
        DatabaseUrl::Postgres(url) => url.clone(),
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

struct Cluster {
    port: u16,
    bin: PathBuf,
    socket_dir: PathBuf,
}

impl Cluster {
    /// Runs one statement with psql over the cluster's socket; its unaligned output.
    fn psql(&self, sql: &str) -> String {
        let out = Command::new(self.bin.join("psql"))
            .args([
                "-X",
                "-q",
                "-t",
                "-A",
                "-v",
                "ON_ERROR_STOP=1",
                "-U",
                "postgres",
                "-h",
            ])
            .arg(&self.socket_dir)
            .args(["-p", &self.port.to_string(), "-d", "postgres", "-c", sql])
            .output()
            .expect("psql");
        assert!(
            out.status.success(),
            "psql `{sql}`: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    }
}

fn cluster() -> &'static Cluster {
    static CLUSTER: OnceLock<Cluster> = OnceLock::new();
    CLUSTER.get_or_init(start_cluster)
}

/// The server binaries: `pg_config --bindir`, else Debian's newest versioned folder.
fn postgres_bin() -> PathBuf {
    if let Ok(out) = Command::new("pg_config").arg("--bindir").output()
        && out.status.success()
    {
        let dir = PathBuf::from(String::from_utf8(out.stdout).unwrap().trim());
        if dir.join("initdb").is_file() {
            return dir;
        }
    }
    let mut versions: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .expect("PostgreSQL's server binaries (Debian: apt-get install postgresql)")
        .filter_map(|e| Some(e.ok()?.path().join("bin")))
        .filter(|bin| bin.join("initdb").is_file())
        .collect();
    versions.sort();
    versions.pop().expect("no initdb under /usr/lib/postgresql")
}

fn running_as_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// `program args…`, as the `postgres` user when we are root.
fn as_cluster_owner(program: &Path) -> Command {
    if running_as_root() {
        let mut c = Command::new("runuser");
        c.args(["-u", "postgres", "--"]).arg(program);
        c
    } else {
        Command::new(program)
    }
}

fn start_cluster() -> Cluster {
    let bin = postgres_bin();
    // Outside the test's temporary folders (those go with each test), owned by the cluster's user.
    let root = std::env::temp_dir().join(format!("heatflex-pg-{}", std::process::id()));
    let data = root.join("data");
    let socket_dir = root.join("socket");
    std::fs::create_dir_all(&socket_dir).unwrap();
    if running_as_root() {
        let status = Command::new("chown")
            .args(["-R", "postgres:postgres"])
            .arg(&root)
            .status()
            .unwrap();
        assert!(status.success(), "chown the test cluster's folder");
    }
    let out = as_cluster_owner(&bin.join("initdb"))
        .args(["-D"])
        .arg(&data)
        .args([
            "-U",
            "postgres",
            "--auth=trust",
            "--encoding=UTF8",
            "--locale=C",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "initdb: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let port = super::free_port();
    // A throw-away cluster: durability is not what is tested, speed is welcome.
    let options = format!(
        "-c listen_addresses=127.0.0.1 -p {port} -k {} -c fsync=off -c synchronous_commit=off -c full_page_writes=off -c max_connections=200",
        socket_dir.display()
    );
    let out = as_cluster_owner(&bin.join("pg_ctl"))
        .args(["-D"])
        .arg(&data)
        .args(["-w", "-l"])
        .arg(root.join("server.log"))
        .args(["-o", &options, "start"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "pg_ctl start: {} {}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    // The watchdog: once this test process is gone, stop the cluster and remove its folder.
    let stop = format!(
        "while kill -0 {pid} 2>/dev/null; do sleep 0.5; done; {runuser}'{pg_ctl}' -D '{data}' -m immediate stop >/dev/null 2>&1; rm -rf '{root}'",
        pid = std::process::id(),
        runuser = if running_as_root() {
            "runuser -u postgres -- "
        } else {
            ""
        },
        pg_ctl = bin.join("pg_ctl").display(),
        data = data.display(),
        root = root.display(),
    );
    // Not waited for: it outlives this process by design (it ends after it, so it leaves no
    // zombie behind).
    #[allow(clippy::zombie_processes)]
    Command::new("setsid")
        .args(["sh", "-c", &stop])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("the test cluster's watchdog");
    Cluster {
        port,
        bin,
        socket_dir,
    }
}
