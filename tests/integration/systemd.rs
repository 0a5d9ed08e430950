//! The service files of `systemd/`: the unit and its drop-ins pass `systemd-analyze verify`, the
//! rules `udevadm verify` and the user file `systemd-sysusers` where those tools exist (each test
//! says so and passes where one does not); the unit keeps its hardening; the device names agree
//! between config.toml, the udev rules and the unit; every rule names one adapter.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn systemd_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("systemd")
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(systemd_dir().join(rel)).unwrap_or_else(|e| panic!("systemd/{rel}: {e}"))
}

const UNIT: &str = "orchard-nav.service";
const CAN_UNIT: &str = "orchard-nav-can0.service";
const DROP_INS: [&str; 2] = ["motor-port.conf", "motor-can0.conf"];
const INSTALLED_BINARY: &str = "/usr/local/bin/orchard-nav";

/// The tool by name, from PATH or the usual directories.
fn tool(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .chain(["/usr/bin", "/usr/sbin", "/bin", "/sbin"].map(PathBuf::from))
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// (section, key, value) of each assignment of a unit file, in order; comments and blank lines
/// dropped, a line ending in a backslash joined with the next.
fn entries(text: &str) -> Vec<(String, String, String)> {
    let mut out = Vec::new();
    let mut section = String::new();
    let mut pending = String::new();
    for line in text.lines() {
        let t = line.trim();
        if pending.is_empty() && (t.is_empty() || t.starts_with('#') || t.starts_with(';')) {
            continue;
        }
        if let Some(cont) = t.strip_suffix('\\') {
            pending.push_str(cont);
            pending.push(' ');
            continue;
        }
        let full = std::mem::take(&mut pending) + t;
        if full.starts_with('[') && full.ends_with(']') {
            section = full[1..full.len() - 1].to_owned();
        } else if let Some((k, v)) = full.split_once('=') {
            out.push((section.clone(), k.trim().to_owned(), v.trim().to_owned()));
        } else {
            panic!("not an assignment: {full:?}");
        }
    }
    out
}

fn values<'a>(entries: &'a [(String, String, String)], section: &str, key: &str) -> Vec<&'a str> {
    entries.iter().filter(|(s, k, _)| s == section && k == key).map(|(_, _, v)| v.as_str()).collect()
}

/// The unit name of a path, as `systemd-escape --path` makes it (systemd.unit(5), "String Escaping").
fn escape_path(path: &str) -> String {
    let trimmed = path.trim_matches('/');
    let mut out = String::new();
    for (i, part) in trimmed.split('/').enumerate() {
        if i > 0 {
            out.push('-');
        }
        for (j, b) in part.bytes().enumerate() {
            let plain = b.is_ascii_alphanumeric() || b == b':' || b == b'_' || (b == b'.' && !(i == 0 && j == 0));
            if plain {
                out.push(b as char);
            } else {
                out.push_str(&format!("\\x{b:02x}"));
            }
        }
    }
    out
}

fn config() -> toml::Table {
    let text = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("config.toml")).unwrap();
    text.parse().unwrap()
}

fn config_str(c: &toml::Table, section: &str, key: &str) -> String {
    c[section][key].as_str().unwrap_or_else(|| panic!("config.toml [{section}] {key}")).to_owned()
}

/// The unit with its `ExecStart=` on the binary just built (verify wants an executable there).
fn unit_for_verify() -> String {
    let unit = read(UNIT);
    let built = env!("CARGO_BIN_EXE_orchard-nav");
    let from = format!("ExecStart={INSTALLED_BINARY} ");
    assert!(unit.contains(&from), "{UNIT} does not start {INSTALLED_BINARY}");
    unit.replace(&from, &format!("ExecStart={built} "))
}

/// Runs `systemd-analyze verify` on the units in `dir`; the lines it printed about them (not about
/// the system's units it loads as dependencies), and whether it failed.
fn verify(analyze: &Path, dir: &Path, units: &[&str]) -> (bool, Vec<String>) {
    let out = Command::new(analyze)
        .args(["verify", "--man=no", "--recursive-errors=no"])
        .args(units.iter().map(|u| dir.join(u)))
        .current_dir(dir)
        .env("LC_ALL", "C")
        .env("SYSTEMD_LOG_COLOR", "0")
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    let dir_name = dir.to_string_lossy().into_owned();
    let ours: Vec<String> =
        text.lines().filter(|l| l.contains(&dir_name) || l.contains("orchard-nav")).map(str::to_owned).collect();
    if !text.trim().is_empty() {
        eprintln!("systemd-analyze verify {units:?}:\n{text}");
    }
    (out.status.success(), ours)
}

#[test]
fn the_units_pass_systemd_analyze_verify() {
    let Some(analyze) = tool("systemd-analyze") else {
        eprintln!("skipped: systemd-analyze is not installed");
        return;
    };
    for drop_in in DROP_INS {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join(UNIT), unit_for_verify()).unwrap();
        std::fs::write(dir.path().join(CAN_UNIT), read(CAN_UNIT)).unwrap();
        let d = dir.path().join(format!("{UNIT}.d"));
        std::fs::create_dir(&d).unwrap();
        std::fs::write(d.join("motor.conf"), read(&format!("{UNIT}.d/{drop_in}"))).unwrap();
        let (ok, ours) = verify(&analyze, dir.path(), &[UNIT, CAN_UNIT]);
        assert!(ok && ours.is_empty(), "systemd-analyze verify with {drop_in}: failed or warned:\n{}", ours.join("\n"));
    }
}

#[test]
fn the_verify_check_sees_a_broken_unit() {
    let Some(analyze) = tool("systemd-analyze") else {
        eprintln!("skipped: systemd-analyze is not installed");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let broken = unit_for_verify().replace("Type=notify\n", "Type=notify\nWatchdogUsec=2s\n");
    std::fs::write(dir.path().join(UNIT), broken).unwrap();
    let (_, ours) = verify(&analyze, dir.path(), &[UNIT]);
    assert!(ours.iter().any(|l| l.contains("WatchdogUsec")), "an unknown key went unnoticed: {ours:?}");
}

#[test]
fn the_rules_pass_udevadm_verify() {
    let Some(udevadm) = tool("udevadm") else {
        eprintln!("skipped: udevadm is not installed");
        return;
    };
    // `udevadm verify` exists from systemd 253 on
    let help = Command::new(&udevadm).args(["verify", "--help"]).output().unwrap();
    if !help.status.success() {
        eprintln!("skipped: this udevadm has no verify command");
        return;
    }
    let out = Command::new(&udevadm).arg("verify").arg(systemd_dir().join("99-orchard-nav.rules")).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "udevadm verify:\n{text}");
}

#[test]
fn sysusers_creates_the_service_user() {
    let conf = read("sysusers.d/orchard-nav.conf");
    assert!(
        conf.lines().any(|l| l.split_whitespace().take(2).eq(["u", "orchard-nav"])),
        "sysusers.d/orchard-nav.conf does not create the user orchard-nav"
    );
    let Some(sysusers) = tool("systemd-sysusers") else {
        eprintln!("skipped: systemd-sysusers is not installed");
        return;
    };
    let root = tempfile::tempdir().unwrap();
    std::fs::create_dir(root.path().join("etc")).unwrap();
    let mut child = Command::new(sysusers)
        .arg("--dry-run")
        .arg(format!("--root={}", root.path().display()))
        .arg("-")
        .env("LC_ALL", "C")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(conf.as_bytes()).unwrap();
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && text.contains("Creating user 'orchard-nav'"), "systemd-sysusers:\n{text}");
}

#[test]
fn the_unit_keeps_its_hardening() {
    let e = entries(&read(UNIT));
    let exactly = |key: &str, want: &str| {
        assert_eq!(values(&e, "Service", key), [want], "{UNIT}: [Service] {key}");
    };
    exactly("Type", "notify");
    exactly("NotifyAccess", "main");
    exactly("ExecStart", &format!("{INSTALLED_BINARY} run --config /etc/orchard-nav/config.toml"));
    exactly("Restart", "on-failure");
    exactly("User", "orchard-nav");
    exactly("Group", "orchard-nav");
    exactly("SupplementaryGroups", "dialout");
    exactly("ProtectSystem", "strict");
    exactly("ProtectHome", "yes");
    exactly("PrivateTmp", "yes");
    exactly("NoNewPrivileges", "yes");
    exactly("CapabilityBoundingSet", "");
    exactly("AmbientCapabilities", "");
    exactly("DevicePolicy", "closed");
    exactly("RestrictAddressFamilies", "AF_UNIX AF_INET AF_INET6 AF_NETLINK AF_CAN");
    exactly("StateDirectory", "orchard-nav");
    exactly("KillSignal", "SIGTERM");
    exactly("TimeoutStopSec", "5");
    exactly("Environment", "RUST_LOG=info");
    for key in ["WatchdogSec", "RestartSec"] {
        let v = values(&e, "Service", key);
        assert!(v.len() == 1 && !v[0].is_empty() && v[0] != "0" && v[0] != "infinity", "{UNIT}: {key} = {v:?}");
    }
    let devices = values(&e, "Service", "DeviceAllow");
    for d in ["/dev/orchard-gnss rw", "/dev/orchard-can rw"] {
        assert!(devices.contains(&d), "{UNIT}: DeviceAllow={d} missing: {devices:?}");
    }
    assert!(!devices.contains(&""), "{UNIT}: an empty DeviceAllow= resets the list");
    // nothing writable but the state directory, nothing that hands privileges back
    for key in ["ReadWritePaths", "ReadWriteDirectories", "PermissionsStartOnly", "PrivilegedExec"] {
        assert!(values(&e, "Service", key).is_empty(), "{UNIT}: {key} widens what the service may do");
    }
    for (s, k, v) in e.iter().filter(|(_, k, _)| k.starts_with("Exec")) {
        assert!(!v.starts_with('+') && !v.starts_with('!'), "{UNIT}: [{s}] {k}={v} runs with privileges");
    }
    // the GNSS receiver's device unit, waited for
    let gnss = format!("{}.device", escape_path("/dev/orchard-gnss"));
    assert_eq!(gnss, "dev-orchard\\x2dgnss.device");
    assert!(values(&e, "Unit", "Requires").contains(&gnss.as_str()), "{UNIT}: Requires={gnss}");
    assert!(values(&e, "Unit", "After").contains(&gnss.as_str()), "{UNIT}: After={gnss}");
}

#[test]
fn the_drop_ins_only_add_dependencies() {
    let mut names = Vec::new();
    for entry in std::fs::read_dir(systemd_dir().join(format!("{UNIT}.d"))).unwrap() {
        names.push(entry.unwrap().file_name().to_string_lossy().into_owned());
    }
    names.sort();
    let mut want: Vec<String> = DROP_INS.iter().map(|s| (*s).to_owned()).collect();
    want.sort();
    assert_eq!(names, want, "the drop-ins of {UNIT}");
    for d in DROP_INS {
        for (s, k, v) in entries(&read(&format!("{UNIT}.d/{d}"))) {
            assert!(
                s == "Unit" && ["BindsTo", "Requires", "Wants", "After"].contains(&k.as_str()),
                "{d}: [{s}] {k}={v}: a drop-in here adds dependencies, nothing else"
            );
        }
    }
    let port = entries(&read(&format!("{UNIT}.d/motor-port.conf")));
    let can = format!("{}.device", escape_path("/dev/orchard-can"));
    assert_eq!(values(&port, "Unit", "BindsTo"), [can.as_str()]);
    assert_eq!(values(&port, "Unit", "After"), [can.as_str()]);
    let can0 = entries(&read(&format!("{UNIT}.d/motor-can0.conf")));
    let iface = format!("{}.device", escape_path("/sys/subsystem/net/devices/can0"));
    assert_eq!(values(&can0, "Unit", "BindsTo"), [iface.as_str()]);
    assert_eq!(values(&can0, "Unit", "Requires"), [CAN_UNIT]);
    assert!(values(&can0, "Unit", "After").contains(&CAN_UNIT));
}

#[test]
fn device_names_and_bit_rate_agree_with_the_configuration() {
    let c = config();
    let gnss = config_str(&c, "gnss", "port");
    let motor = config_str(&c, "motor", "port");
    let unit = entries(&read(UNIT));
    let allowed = values(&unit, "Service", "DeviceAllow");
    let rules = rules();
    for port in [&gnss, &motor] {
        assert!(allowed.contains(&format!("{port} rw").as_str()), "{UNIT} does not allow {port}");
        let name = port.strip_prefix("/dev/").unwrap();
        let giving = rules.iter().filter(|r| !r.commented && r.symlink.as_deref() == Some(name)).count();
        assert_eq!(giving, 1, "rules giving /dev/{name}: {giving}");
    }
    // our escaping, as systemd's own tool does it
    if let Some(tool) = tool("systemd-escape") {
        for path in [gnss.as_str(), motor.as_str(), "/sys/subsystem/net/devices/can0"] {
            let out = Command::new(&tool).args(["--path", path]).output().unwrap();
            assert_eq!(String::from_utf8_lossy(&out.stdout).trim(), escape_path(path), "{path}");
        }
    }
    // the SocketCAN bring-up at the configured bit rate, on the configured interface
    let kbps = c["motor"]["can_bitrate_kbps"].as_integer().unwrap();
    let can_unit = entries(&read(CAN_UNIT));
    assert_eq!(values(&can_unit, "Service", "Environment"), [format!("CAN_BITRATE={}", kbps * 1000).as_str()]);
    let iface = config_str(&c, "motor", "can_interface");
    let start = values(&can_unit, "Service", "ExecStart");
    assert_eq!(start, [format!("ip link set {iface} up type can bitrate ${{CAN_BITRATE}} restart-ms 100").as_str()]);
    assert_eq!(
        values(&can_unit, "Install", "WantedBy"),
        [format!("{}.device", escape_path(&format!("/sys/subsystem/net/devices/{iface}"))).as_str()]
    );
}

/// One rule of the rules file: its match and assignment keys.
struct Rule {
    line: usize,
    /// A documented alternative (`#KEY==...` in the file), held to the same standard.
    commented: bool,
    text: String,
    symlink: Option<String>,
}

fn rules() -> Vec<Rule> {
    let text = read("99-orchard-nav.rules");
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        let (commented, body) = match t.strip_prefix('#') {
            // a commented-out rule starts with a key right after the '#'
            Some(rest) if rest.starts_with(|c: char| c.is_ascii_uppercase()) && rest.contains("==") => (true, rest),
            Some(_) => continue,
            None if t.is_empty() => continue,
            None => (false, t),
        };
        assert!(!body.ends_with('\\'), "line {}: no continuation lines, please", i + 1);
        let symlink = body.split("SYMLINK+=\"").nth(1).map(|r| r.split('"').next().unwrap().to_owned());
        out.push(Rule { line: i + 1, commented, text: body.to_owned(), symlink });
    }
    out
}

#[test]
fn every_rule_names_one_adapter() {
    let rules = rules();
    let naming: Vec<&Rule> = rules.iter().filter(|r| r.symlink.is_some()).collect();
    assert!(naming.iter().filter(|r| !r.commented).count() >= 2, "the rules give no names");
    for r in naming {
        let ctx = format!("99-orchard-nav.rules:{}: {}", r.line, r.text);
        for key in [r#"TAG+="systemd""#, r#"GROUP="dialout""#, r#"MODE="0660""#, r#"SUBSYSTEMS=="usb""#] {
            assert!(r.text.contains(key), "{ctx}\n  lacks {key}");
        }
        let by_serial = r.text.contains("ATTRS{serial}==") || r.text.contains("ENV{ID_SERIAL_SHORT}==");
        let by_port = r.text.contains("ENV{ID_PATH}==") || r.text.contains("KERNELS==");
        assert!(by_serial || by_port, "{ctx}\n  matches a kind of adapter, not one adapter (no serial, no port)");
        assert!(r.text.contains("ATTRS{idVendor}==") && r.text.contains("ATTRS{idProduct}=="), "{ctx}\n  no USB id");
        // a CH340 has no serial number: only its port tells two apart
        if r.text.contains(r#"ATTRS{idVendor}=="1a86""#) {
            assert!(by_port && !by_serial, "{ctx}\n  a CH340 can only be told by its USB port");
        }
        // the rules run for ttys only (SUBSYSTEM!="tty" jumps past them)
        assert!(!r.text.contains("SUBSYSTEM=="), "{ctx}\n  the tty section needs no SUBSYSTEM match");
    }
    let text = read("99-orchard-nav.rules");
    let tty_section = text.split("GOTO=\"orchard_nav_serial_done\"").nth(1).unwrap();
    let tty_section = tty_section.split("LABEL=\"orchard_nav_serial_done\"").next().unwrap();
    assert!(
        rules.iter().filter(|r| r.symlink.is_some()).all(|r| tty_section.contains(&r.text)),
        "a naming rule outside the tty section"
    );
}

#[test]
fn the_escaping_follows_systemd() {
    assert_eq!(escape_path("/dev/orchard-gnss"), "dev-orchard\\x2dgnss");
    assert_eq!(escape_path("/dev/ttyUSB0"), "dev-ttyUSB0");
    assert_eq!(escape_path("/sys/subsystem/net/devices/can0"), "sys-subsystem-net-devices-can0");
    assert_eq!(escape_path("/var/lib/orchard nav/.x"), "var-lib-orchard\\x20nav-.x");
}
