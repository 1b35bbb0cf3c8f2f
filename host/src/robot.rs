//! The bus map: several buses from one host, and the robot file that names their joints.
//!
//! A classic CAN bus carries four actuators at 1 kHz (docs/protocol.md), so a robot needs
//! several. `--bus NAME=SPEC` may repeat (`--bus left=iceoryx2:left --bus
//! right=socketcan:can1`), and a plain `--bus SPEC` is the one unnamed bus of before. Nodes are
//! then addressed as `BUS/NODE` (`left/2`), or by a joint name from a robot file:
//!
//! ```toml
//! [buses]
//! left = "iceoryx2:left"
//! right = "iceoryx2:right"
//!
//! [joints.left_knee]
//! bus = "left"
//! node = 2
//! # optional: joint angle (rad) -> moment arm (m), linear in between, held beyond the ends
//! moment_arm = [[-1.0, 0.030], [0.0, 0.034], [1.0, 0.031]]
//! ```
//!
//! Every check happens here, before any bus is opened: a bad file or address is a
//! [`HostError::Input`] (exit 2) that names the file, the joint or the bus.
//!
//! ```
//! use vlca_host::robot::BusMap;
//! let map = BusMap::from_args(&["left=iceoryx2:l".into(), "right=iceoryx2:r".into()], None)
//!     .unwrap();
//! let t = map.resolve("right/3").unwrap();
//! assert_eq!((map.label(t.bus), t.node.raw()), ("right", 3));
//! ```

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use serde::Deserialize;
use vlca_protocol::NodeId;

use crate::error::{HostError, Result};
use crate::transport::BusSpec;

/// One bus of the map.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BusEntry {
    /// Its name (`left`); `None` for the one bus of a plain `--bus SPEC`.
    pub name: Option<String>,
    /// How to open it.
    pub spec: BusSpec,
}

/// Joint angle (rad) to moment arm (m): points in increasing angle, linear in between and held
/// beyond the ends (what turns an elastomer force into a joint torque).
#[derive(Clone, Debug, PartialEq)]
pub struct MomentArm {
    /// `(angle_rad, arm_m)`, angles strictly increasing, arms finite and positive.
    pub points: Vec<(f64, f64)>,
}

impl MomentArm {
    /// The moment arm at `angle_rad`, m.
    pub fn at(&self, angle_rad: f64) -> f64 {
        let p = &self.points;
        let (Some(first), Some(last)) = (p.first(), p.last()) else {
            return f64::NAN;
        };
        if angle_rad <= first.0 {
            return first.1;
        }
        if angle_rad >= last.0 {
            return last.1;
        }
        for w in p.windows(2) {
            let ((a0, m0), (a1, m1)) = (w[0], w[1]);
            if angle_rad <= a1 {
                return m0 + (m1 - m0) * (angle_rad - a0) / (a1 - a0);
            }
        }
        last.1
    }
}

/// A named joint: an actuator on one bus of the map.
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// Its name in the robot file.
    pub name: String,
    /// Index of its bus in [`BusMap::buses`].
    pub bus: usize,
    /// Its node id on that bus.
    pub node: NodeId,
    /// Its moment-arm table, when the file gives one.
    pub moment_arm: Option<MomentArm>,
}

/// A node on one bus of the map.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Target {
    /// Index of the bus in [`BusMap::buses`].
    pub bus: usize,
    /// Node id on it.
    pub node: NodeId,
}

/// The buses a command works on, and the joints of the robot file.
#[derive(Clone, Debug, PartialEq)]
pub struct BusMap {
    /// In the order given (the robot file's in name order, then added `--bus`es).
    pub buses: Vec<BusEntry>,
    /// The robot file's joints, in name order; empty without one.
    pub joints: Vec<Joint>,
}

impl Default for BusMap {
    /// The one unnamed default bus, `iceoryx2:vlca`.
    fn default() -> Self {
        Self {
            buses: vec![BusEntry {
                name: None,
                spec: BusSpec::default(),
            }],
            joints: Vec::new(),
        }
    }
}

/// The robot file as written; checked into a [`BusMap`] by [`BusMap::from_robot_text`].
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotFile {
    #[serde(default)]
    buses: BTreeMap<String, String>,
    #[serde(default)]
    joints: BTreeMap<String, JointFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct JointFile {
    bus: String,
    node: i64,
    moment_arm: Option<Vec<(f64, f64)>>,
}

/// Checks a bus or joint name: not empty, only letters, digits, `_`, `-`, `.` (it appears in
/// MCAP topic names and in `BUS/NODE`).
pub fn check_name(what: &str, name: &str) -> Result<()> {
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-' || c == '.')
    {
        return Err(HostError::Input(format!(
            "{what} `{name}`: a name holds only letters, digits, `_`, `-`, `.` and is not empty"
        )));
    }
    Ok(())
}

fn node_of(text: &str, what: &str) -> Result<NodeId> {
    text.parse::<i64>()
        .ok()
        .and_then(|n| u8::try_from(n).ok())
        .and_then(NodeId::actuator)
        .ok_or_else(|| {
            HostError::Input(format!(
                "{what}: node `{text}` is not a node id 1..={}",
                NodeId::MAX
            ))
        })
}

impl BusMap {
    /// The map of the command line: the `--bus` values (`NAME=SPEC`, repeatable, or one plain
    /// `SPEC`) and the `--robot` file. With a robot file, a `--bus NAME=SPEC` whose name the
    /// file has replaces that bus's spec (a simulated stand-in for a real bus), another name
    /// adds a bus. Without either, the default bus.
    pub fn from_args(bus_args: &[String], robot: Option<&Path>) -> Result<Self> {
        let mut map = match robot {
            Some(p) => Self::from_robot_file(p)?,
            None => Self {
                buses: Vec::new(),
                joints: Vec::new(),
            },
        };
        let plain = bus_args.iter().filter(|a| split_named(a).is_none()).count();
        if plain > 0 && (bus_args.len() > 1 || robot.is_some()) {
            return Err(HostError::Input(
                "--bus: with several buses (or --robot) each needs a name, --bus NAME=SPEC".into(),
            ));
        }
        let mut seen: Vec<&str> = Vec::new();
        for arg in bus_args {
            match split_named(arg) {
                None => map.buses.push(BusEntry {
                    name: None,
                    spec: arg.parse()?,
                }),
                Some((name, spec)) => {
                    check_name("--bus", name)?;
                    if seen.contains(&name) {
                        return Err(HostError::Input(format!(
                            "--bus: the bus name `{name}` is given twice"
                        )));
                    }
                    seen.push(name);
                    let spec: BusSpec = spec.parse()?;
                    match map.index(name) {
                        // Only a robot file's bus can be there already: replace its spec.
                        Some(i) => map.buses[i].spec = spec,
                        None => map.buses.push(BusEntry {
                            name: Some(name.to_string()),
                            spec,
                        }),
                    }
                }
            }
        }
        if map.buses.is_empty() {
            map.buses.push(BusEntry {
                name: None,
                spec: BusSpec::default(),
            });
        }
        map.check_distinct_specs("--bus")?;
        Ok(map)
    }

    fn check_distinct_specs(&self, what: &str) -> Result<()> {
        for (i, a) in self.buses.iter().enumerate() {
            if let Some(b) = self.buses[..i].iter().find(|b| b.spec == a.spec) {
                return Err(HostError::Input(format!(
                    "{what}: buses `{}` and `{}` are both {} (one bus under two names would \
                     send every command twice)",
                    b.name.as_deref().unwrap_or("-"),
                    a.name.as_deref().unwrap_or("-"),
                    a.spec
                )));
            }
        }
        Ok(())
    }

    /// Reads and checks a robot file (exit 2 when it is missing or wrong, with the file's name).
    pub fn from_robot_file(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| {
            HostError::Input(format!("--robot {}: cannot read it: {e}", path.display()))
        })?;
        Self::from_robot_text(&text).map_err(|e| match e {
            HostError::Input(m) => HostError::Input(format!("--robot {}: {m}", path.display())),
            other => other,
        })
    }

    /// Parses and checks the text of a robot file: every bus spec parses, every joint names a
    /// bus of the file and a node id 1..=15, no two joints share a (bus, node), moment-arm
    /// tables have increasing angles and positive arms.
    pub fn from_robot_text(text: &str) -> Result<Self> {
        let file: RobotFile = toml::from_str(text).map_err(|e| {
            HostError::Input(format!(
                "not a valid robot file (TOML): {}",
                e.to_string().trim()
            ))
        })?;
        if file.buses.is_empty() {
            return Err(HostError::Input(
                "no [buses]: a robot file names at least one bus (name = \"SPEC\")".into(),
            ));
        }
        let mut buses = Vec::new();
        for (name, spec) in &file.buses {
            check_name("bus", name)?;
            let spec: BusSpec = spec
                .parse()
                .map_err(|e| HostError::Input(format!("bus `{name}`: {e}")))?;
            buses.push(BusEntry {
                name: Some(name.clone()),
                spec,
            });
        }
        let mut map = Self {
            buses,
            joints: Vec::new(),
        };
        map.check_distinct_specs("[buses]")?;
        for (name, j) in &file.joints {
            check_name("joint", name)?;
            if name.chars().all(|c| c.is_ascii_digit()) {
                return Err(HostError::Input(format!(
                    "joint `{name}`: a joint name is not a number (numbers are node ids)"
                )));
            }
            let bus = map.index(&j.bus).ok_or_else(|| {
                HostError::Input(format!(
                    "joint `{name}`: unknown bus `{}` (the file's buses: {})",
                    j.bus,
                    map.names().join(", ")
                ))
            })?;
            let node = node_of(&j.node.to_string(), &format!("joint `{name}`"))?;
            if let Some(other) = map.joints.iter().find(|o| o.bus == bus && o.node == node) {
                return Err(HostError::Input(format!(
                    "joints `{}` and `{name}` are both node {node} on bus `{}`",
                    other.name, j.bus
                )));
            }
            let moment_arm = match &j.moment_arm {
                None => None,
                Some(points) => Some(check_moment_arm(name, points)?),
            };
            map.joints.push(Joint {
                name: name.clone(),
                bus,
                node,
                moment_arm,
            });
        }
        Ok(map)
    }

    /// The index of bus `name`.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.buses
            .iter()
            .position(|b| b.name.as_deref() == Some(name))
    }

    /// The buses' names (`-` for the unnamed one).
    pub fn names(&self) -> Vec<&str> {
        (0..self.buses.len()).map(|i| self.label(i)).collect()
    }

    /// Bus `i`'s name for messages and tables: its name, or `-` for the unnamed bus.
    pub fn label(&self, i: usize) -> &str {
        self.buses
            .get(i)
            .and_then(|b| b.name.as_deref())
            .unwrap_or("-")
    }

    /// True for the map of before: one bus, no name (topics and output stay as they were).
    pub fn is_single_unnamed(&self) -> bool {
        self.buses.len() == 1 && self.buses[0].name.is_none()
    }

    /// Resolves one address: `BUS/NODE`, a joint name, or a plain node id (only with one bus).
    pub fn resolve(&self, addr: &str) -> Result<Target> {
        let addr = addr.trim();
        if let Some((bus, node)) = addr.split_once('/') {
            let b = self.index(bus).ok_or_else(|| {
                HostError::Input(format!(
                    "--node {addr}: unknown bus `{bus}` (buses: {})",
                    self.names().join(", ")
                ))
            })?;
            return Ok(Target {
                bus: b,
                node: node_of(node, &format!("--node {addr}"))?,
            });
        }
        if addr.chars().all(|c| c.is_ascii_digit()) && !addr.is_empty() {
            if self.buses.len() > 1 {
                return Err(HostError::Input(format!(
                    "--node {addr}: there are {} buses; write BUS/{addr} ({}) or a joint name",
                    self.buses.len(),
                    self.names()
                        .iter()
                        .map(|n| format!("{n}/{addr}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
            return Ok(Target {
                bus: 0,
                node: node_of(addr, "--node")?,
            });
        }
        match self.joints.iter().find(|j| j.name == addr) {
            Some(j) => Ok(Target {
                bus: j.bus,
                node: j.node,
            }),
            None => Err(HostError::Input(format!(
                "--node {addr}: not a node id, BUS/NODE or joint name{}",
                if self.joints.is_empty() {
                    " (no --robot file names joints)".to_string()
                } else {
                    format!(
                        " (joints: {})",
                        self.joints
                            .iter()
                            .map(|j| j.name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    )
                }
            ))),
        }
    }

    /// Resolves the `--node` values of a command into nodes per bus (buses without one left
    /// out, each bus's nodes in the order given). With no address: node 1 on a single bus,
    /// every joint with a robot file; several buses without a robot file need addresses. An
    /// address given twice is refused.
    pub fn resolve_all(&self, addrs: &[String]) -> Result<Vec<(usize, Vec<NodeId>)>> {
        let targets: Vec<Target> = if addrs.is_empty() {
            if !self.joints.is_empty() {
                self.joints
                    .iter()
                    .map(|j| Target {
                        bus: j.bus,
                        node: j.node,
                    })
                    .collect()
            } else if self.buses.len() == 1 {
                vec![Target {
                    bus: 0,
                    node: NodeId::actuator(1).unwrap_or(NodeId::BROADCAST),
                }]
            } else {
                return Err(HostError::Input(
                    "--node: with several buses, name the nodes (BUS/NODE or joint names)".into(),
                ));
            }
        } else {
            addrs
                .iter()
                .map(|a| self.resolve(a))
                .collect::<Result<_>>()?
        };
        let mut out: Vec<(usize, Vec<NodeId>)> = Vec::new();
        for t in targets {
            match out.iter_mut().find(|(b, _)| *b == t.bus) {
                Some((_, nodes)) if nodes.contains(&t.node) => {
                    return Err(HostError::Input(format!(
                        "--node: {} is given twice",
                        self.address(t)
                    )))
                }
                Some((_, nodes)) => nodes.push(t.node),
                None => out.push((t.bus, vec![t.node])),
            }
        }
        out.sort_by_key(|(b, _)| *b);
        Ok(out)
    }

    /// `t` as the user writes it: `left/2`, or `2` on the unnamed bus.
    pub fn address(&self, t: Target) -> String {
        match self.buses.get(t.bus).and_then(|b| b.name.as_deref()) {
            Some(name) => format!("{name}/{}", t.node),
            None => t.node.to_string(),
        }
    }

    /// The joint at `t`, if the robot file names one.
    pub fn joint_at(&self, t: Target) -> Option<&Joint> {
        self.joints
            .iter()
            .find(|j| j.bus == t.bus && j.node == t.node)
    }
}

impl fmt::Display for BusMap {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let parts: Vec<String> = self
            .buses
            .iter()
            .map(|b| match &b.name {
                Some(n) => format!("{n}={}", b.spec),
                None => b.spec.to_string(),
            })
            .collect();
        write!(f, "{}", parts.join(" "))
    }
}

/// `NAME=SPEC` split in two; `None` for a plain spec (no `=`, or a `:` before it).
fn split_named(arg: &str) -> Option<(&str, &str)> {
    let (name, spec) = arg.split_once('=')?;
    (!name.contains(':')).then_some((name, spec))
}

fn check_moment_arm(joint: &str, points: &[(f64, f64)]) -> Result<MomentArm> {
    let bad = |why: &str| HostError::Input(format!("joint `{joint}`: moment_arm: {why}"));
    if points.is_empty() {
        return Err(bad("the table is empty (give [[angle_rad, arm_m], ...])"));
    }
    for (i, (a, m)) in points.iter().enumerate() {
        if !a.is_finite() || !m.is_finite() || *m <= 0.0 {
            return Err(bad(&format!(
                "point {i} [{a}, {m}]: angles finite, arms finite and positive, m"
            )));
        }
        if i > 0 && *a <= points[i - 1].0 {
            return Err(bad(&format!(
                "point {i}: angles must increase ({a} after {})",
                points[i - 1].0
            )));
        }
    }
    Ok(MomentArm {
        points: points.to_vec(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[buses]
left = "iceoryx2:left"
right = "iceoryx2:right"

[joints.left_knee]
bus = "left"
node = 2
moment_arm = [[-1.0, 0.030], [0.0, 0.034], [1.0, 0.031]]

[joints.right_knee]
bus = "right"
node = 2
"#;

    fn input_error(text: &str) -> String {
        match BusMap::from_robot_text(text) {
            Err(e @ HostError::Input(_)) => {
                assert_eq!(e.exit_code(), crate::error::exit::USAGE);
                e.to_string()
            }
            other => panic!("accepted or wrong error: {other:?}"),
        }
    }

    #[test]
    fn the_example_robot_has_twelve_joints_on_three_buses() {
        let map = BusMap::from_robot_text(include_str!("../robots/biped.toml")).unwrap();
        assert_eq!(map.names(), ["left", "right", "torso"]);
        assert_eq!(map.joints.len(), 12);
        let per_bus = map.resolve_all(&[]).unwrap();
        assert!(
            per_bus.iter().all(|(_, nodes)| nodes.len() == 4),
            "{per_bus:?}"
        );
        let knee = map.resolve("right_knee").unwrap();
        assert_eq!(map.address(knee), "right/4");
        assert!(map.joint_at(knee).unwrap().moment_arm.is_some());
    }

    #[test]
    fn a_robot_file_names_buses_joints_and_moment_arms() {
        let map = BusMap::from_robot_text(GOOD).unwrap();
        assert_eq!(map.names(), ["left", "right"]);
        let t = map.resolve("right_knee").unwrap();
        assert_eq!((map.label(t.bus), t.node.raw()), ("right", 2));
        assert_eq!(
            map.resolve("left/2").unwrap(),
            map.resolve("left_knee").unwrap()
        );
        let arm = map.joints[0].moment_arm.as_ref().unwrap();
        assert!((arm.at(-0.5) - 0.032).abs() < 1e-12);
        assert_eq!(arm.at(-9.0), 0.030);
        assert_eq!(arm.at(9.0), 0.031);
        // No --node: every joint, per bus.
        let all = map.resolve_all(&[]).unwrap();
        assert_eq!(all.len(), 2);
        assert!(all.iter().all(|(_, n)| n.len() == 1));
    }

    #[test]
    fn bad_toml_is_a_usage_error() {
        let e = input_error("[buses\nleft = 1");
        assert!(e.contains("TOML"), "{e}");
        let e = input_error(
            "[buses]\nleft = \"iceoryx2:l\"\n[joints.a]\nbus = \"left\"\nnode = 1\nspeed = 3\n",
        );
        assert!(e.contains("speed"), "{e}");
        let e = input_error("");
        assert!(e.contains("no [buses]"), "{e}");
    }

    #[test]
    fn an_unknown_bus_is_named() {
        let e = input_error(&GOOD.replace("bus = \"right\"", "bus = \"middle\""));
        assert!(
            e.contains("unknown bus `middle`") && e.contains("left, right"),
            "{e}"
        );
    }

    #[test]
    fn a_duplicate_joint_is_refused() {
        let twice = format!("{GOOD}\n[joints.left_knee]\nbus = \"right\"\nnode = 3\n");
        let e = input_error(&twice);
        assert!(e.contains("left_knee") && e.contains("duplicate"), "{e}");
    }

    #[test]
    fn a_duplicate_bus_and_node_is_refused() {
        let e = input_error(&GOOD.replace("bus = \"right\"", "bus = \"left\""));
        assert!(
            e.contains("left_knee") && e.contains("right_knee") && e.contains("node 2"),
            "{e}"
        );
        let e = input_error("[buses]\na = \"iceoryx2:x\"\nb = \"iceoryx2:x\"\n");
        assert!(e.contains("both iceoryx2:x"), "{e}");
    }

    #[test]
    fn bad_values_in_a_robot_file_are_named() {
        for (from, to, says) in [
            ("node = 2\nmoment", "node = 16\nmoment", "1..=15"),
            ("node = 2\nmoment", "node = -1\nmoment", "1..=15"),
            ("\"iceoryx2:left\"", "\"usb:1\"", "unknown bus kind"),
            ("[1.0, 0.031]", "[-2.0, 0.031]", "must increase"),
            ("[0.0, 0.034]", "[0.0, -0.034]", "positive"),
            (
                "[joints.left_knee]",
                "[joints.\"left knee\"]",
                "only letters",
            ),
            ("[joints.left_knee]", "[joints.7]", "not a number"),
        ] {
            assert!(GOOD.contains(from), "{from}");
            let e = input_error(&GOOD.replacen(from, to, 1));
            assert!(e.contains(says), "{from} -> {to}: {e}");
        }
    }

    #[test]
    fn a_missing_robot_file_is_a_usage_error() {
        let e = BusMap::from_args(&[], Some(Path::new("/nonexistent/robot.toml"))).unwrap_err();
        assert_eq!(e.exit_code(), crate::error::exit::USAGE);
        assert!(e.to_string().contains("cannot read"), "{e}");
    }

    #[test]
    fn bus_arguments_name_buses_or_keep_the_plain_one() {
        let plain = BusMap::from_args(&["iceoryx2:leg".into()], None).unwrap();
        assert!(plain.is_single_unnamed());
        assert_eq!(plain.resolve("2").unwrap().node.raw(), 2);
        assert!(BusMap::from_args(&[], None).unwrap().is_single_unnamed());
        // A python-can channel may hold `=`-free colons; a spec is never mistaken for a name.
        let pc = BusMap::from_args(&["python-can:slcan:/dev/ttyACM0".into()], None).unwrap();
        assert!(pc.is_single_unnamed());
        let two = BusMap::from_args(&["a=iceoryx2:a".into(), "b=iceoryx2:b".into()], None).unwrap();
        let e = two.resolve("2").unwrap_err().to_string();
        assert!(e.contains("a/2, b/2"), "{e}");
        assert!(two
            .resolve("c/1")
            .unwrap_err()
            .to_string()
            .contains("unknown bus `c`"));
        assert!(two.resolve("a/0").is_err() && two.resolve("a/16").is_err());
        let e = two
            .resolve_all(&["a/1".into(), "a/1".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("a/1 is given twice"), "{e}");
        assert!(
            two.resolve_all(&[]).is_err(),
            "several buses need addresses"
        );
        for bad in [
            vec!["iceoryx2:a".to_string(), "b=iceoryx2:b".into()],
            vec!["a=iceoryx2:a".into(), "a=iceoryx2:b".into()],
            vec!["a=iceoryx2:x".into(), "b=iceoryx2:x".into()],
            vec!["a b=iceoryx2:x".into()],
            vec!["a=nonsense".into()],
        ] {
            let e = BusMap::from_args(&bad, None).unwrap_err();
            assert_eq!(e.exit_code(), crate::error::exit::USAGE, "{bad:?}");
        }
    }

    #[test]
    fn a_bus_argument_replaces_a_robot_bus_by_name() {
        let dir = std::env::temp_dir().join(format!("vlca-robot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("r.toml");
        std::fs::write(&p, GOOD).unwrap();
        let map = BusMap::from_args(&["left=iceoryx2:stand-in".into()], Some(&p)).unwrap();
        assert_eq!(map.buses[0].spec.to_string(), "iceoryx2:stand-in");
        assert_eq!(map.joints.len(), 2);
        assert!(BusMap::from_args(&["iceoryx2:x".into()], Some(&p)).is_err());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
