//! A node with ROS naming rules and typed entities for [`egtqc_msgs`] types.
//!
//! ros2-client takes names as (namespace, base) pairs and has no remapping; users of a ROS
//! node expect `~/name` to be private, relative names to follow `__ns`, and `-r from:=to` to
//! work, so resolution lives here.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use egtqc_msgs::{RosService, RosType};
use ros2_client::{
    Client, Context, Message, MessageTypeName, Name, Node, NodeName, NodeOptions, ParameterValue,
    Publisher, QosProfile, Server, ServiceMapping, ServiceTypeName, Subscription,
};

use crate::endpoints::{Created, Role};
use crate::params::ParamSpec;
use crate::RosError;

/// What a node is called and how it is configured, after command-line overrides.
#[derive(Debug, Clone)]
pub struct NodeSetup {
    /// Base name (`__node` remap applied).
    pub name: String,
    /// Namespace, `/` for the root (`__ns` remap applied).
    pub namespace: String,
    /// Name remaps `from:=to` as given (resolved against this node when applied).
    pub remaps: Vec<(String, String)>,
    /// Declared parameters with their (possibly overridden) initial values.
    pub params: Vec<ParamSpec>,
}

impl NodeSetup {
    /// The node's fully qualified name, e.g. `/egtqc_policy` (before DDS exists: the default
    /// DDS Security enclave, see [`crate::open_context_in`]).
    pub fn fully_qualified_name(&self) -> String {
        format!("{}/{}", self.namespace.trim_end_matches('/'), self.name)
    }

    /// Where a node records under `--record DIR`: `DIR/<folder>`, or with a namespace
    /// `DIR/<namespace>/<folder>` (`DIR/robot0/sim_bridge`), so that the nodes of several
    /// robots in their namespaces (a fleet) record into one folder without colliding.
    pub fn bag_folder(&self, record: &std::path::Path, folder: &str) -> std::path::PathBuf {
        let namespace = self.namespace.trim_matches('/');
        if namespace.is_empty() {
            record.join(folder)
        } else {
            record.join(namespace).join(folder)
        }
    }
}

/// A parameter value that `ros2 param set` (or the node itself) has just accepted.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamChange {
    /// Parameter name.
    pub name: String,
    /// The new value (validated against the declaration).
    pub value: ParameterValue,
}

/// How long dropping a [`RosNode`] waits for its spinner thread to finish.
const SPINNER_JOIN_LIMIT: Duration = Duration::from_secs(2);

/// The spinner thread; dropping it waits (boundedly) for the thread to end.
///
/// The spinner owns the parameter servers and two readers. They must be dropped while the
/// DDS participant is still alive: RustDDS removes an entity through the participant's event
/// loop and logs `Cannot remove Reader/Writer … Disconnected` at error level when that loop
/// is already gone. Joining here, before the node's [`Context`] goes, orders it so.
struct SpinnerThread(Option<JoinHandle<()>>);

impl Drop for SpinnerThread {
    fn drop(&mut self) {
        let Some(handle) = self.0.take() else { return };
        let deadline = Instant::now() + SPINNER_JOIN_LIMIT;
        while !handle.is_finished() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(2));
        }
        if handle.is_finished() {
            if handle.join().is_err() {
                tracing::error!("the ROS spinner thread panicked");
            }
        } else {
            tracing::debug!("the ROS spinner did not stop within {SPINNER_JOIN_LIMIT:?}");
        }
    }
}

/// A ros2-client node plus the naming rules, its spinner thread and parameter changes.
///
/// Shutdown order: drop the publishers, subscriptions and servers made with it first (declare
/// them before the `RosNode` in a struct, or after it in a function), then the `RosNode`: it
/// stops and joins the spinner before releasing its hold on the DDS participant, so RustDDS
/// removes every entity cleanly.
pub struct RosNode {
    // Field order is drop order: the node (which signals the spinner to stop), the spinner
    // (joined), then the context, the participant's last owner in a normal run.
    node: Node,
    spinner: SpinnerThread,
    context: Context,
    name: NodeName,
    remaps: Vec<(String, String)>,
    changes: Receiver<ParamChange>,
    locks: Locks,
    /// Every publisher, subscription and server made with it (see [`RosNode::created`]).
    created: Vec<Created>,
}

/// Parameters that refuse every change for now, each with the reason the caller sees (a
/// managed node's `checkpoint` while one is loaded, say).
type Locks = Arc<Mutex<Vec<(String, String)>>>;

fn lock_reason(locks: &Locks, name: &str) -> Option<String> {
    let locks = locks.lock().unwrap_or_else(PoisonError::into_inner);
    locks
        .iter()
        .find(|(n, _)| n == name)
        .map(|(_, reason)| reason.clone())
}

/// Node options with the declared parameters, their validator and a set action that reports
/// changes on `changes`. Until `created` is set the validator passes everything: ros2-client
/// runs it on the declared values too, which were checked when the overrides were applied,
/// and read-only ones must pass there.
fn node_options(
    params: &[ParamSpec],
    created: &Arc<AtomicBool>,
    locks: &Locks,
    changes: Sender<ParamChange>,
) -> NodeOptions {
    let mut options = NodeOptions::new()
        .enable_rosout(true)
        .start_parameter_services(true);
    for p in params {
        options = options.declare_parameter(p.name, p.value.clone());
    }
    let specs = params.to_vec();
    let created_in_validator = Arc::clone(created);
    let locks = Arc::clone(locks);
    options = options.parameter_validator(Box::new(move |name, value| {
        match specs.iter().find(|p| p.name == name) {
            Some(_) if !created_in_validator.load(Ordering::Acquire) => Ok(()),
            Some(_) if lock_reason(&locks, name).is_some() => {
                Err(lock_reason(&locks, name).unwrap_or_default())
            }
            Some(spec) => spec.validate(value),
            None => Err(format!("parameter `{name}` is not declared")),
        }
    }));
    let created_in_action = Arc::clone(created);
    options.parameter_set_action(Box::new(move |name, value| {
        if created_in_action.load(Ordering::Acquire) {
            // The receiver goes with the node; a change after that has no one to tell.
            let _ = changes.send(ParamChange {
                name: name.to_string(),
                value: value.clone(),
            });
        }
        Ok(())
    }))
}

impl RosNode {
    /// Creates the node with its parameters declared and served (`ros2 param` works once
    /// [`RosNode::start_spinner`] ran).
    ///
    /// # Errors
    /// A bad node name or namespace, or DDS refusing the node's entities.
    pub fn create(context: &Context, setup: NodeSetup) -> Result<Self, RosError> {
        let name = NodeName::new(&setup.namespace, &setup.name).map_err(|e| RosError::Name {
            name: format!("{}/{}", setup.namespace, setup.name),
            reason: e.to_string(),
        })?;
        let created = Arc::new(AtomicBool::new(false));
        let (tx, changes) = mpsc::channel();
        let locks = Locks::default();
        let options = node_options(&setup.params, &created, &locks, tx);
        let node = context
            .new_node(name.clone(), options)
            .map_err(|e| RosError::Node {
                name: name.fully_qualified_name(),
                message: format!("{e:?}"),
            })?;
        created.store(true, Ordering::Release);
        let mut remaps = Vec::new();
        for (from, to) in setup.remaps {
            if from.starts_with("__") {
                continue; // __node/__ns are already in `setup`
            }
            let from = resolve_name(&name, &from)?;
            let to = resolve_name(&name, &to)?;
            remaps.push((from, to));
        }
        Ok(Self {
            node,
            spinner: SpinnerThread(None),
            context: context.clone(),
            name,
            remaps,
            changes,
            created: Vec::new(),
            locks,
        })
    }

    /// Makes parameter `name` refuse every change (from `ros2 param set` and from the node
    /// itself) with `reason`, until [`RosNode::unlock_parameter`].
    pub fn lock_parameter(&self, name: &str, reason: &str) {
        let mut locks = self.locks.lock().unwrap_or_else(PoisonError::into_inner);
        locks.retain(|(n, _)| n != name);
        locks.push((name.to_string(), reason.to_string()));
    }

    /// Lets parameter `name` change again (within its declaration).
    pub fn unlock_parameter(&self, name: &str) {
        let mut locks = self.locks.lock().unwrap_or_else(PoisonError::into_inner);
        locks.retain(|(n, _)| n != name);
    }

    /// The parameter changes accepted since the last call, oldest first (never blocks).
    pub fn parameter_changes(&self) -> Vec<ParamChange> {
        self.changes.try_iter().collect()
    }

    /// The fully qualified node name, e.g. `/egtqc_policy`.
    pub fn fully_qualified_name(&self) -> String {
        self.name.fully_qualified_name()
    }

    /// The ros2-client node (parameters, graph queries).
    pub fn node(&self) -> &Node {
        &self.node
    }

    /// Resolves `name` (`~/private`, `relative`, `/absolute`) against this node and applies
    /// the remaps.
    ///
    /// # Errors
    /// [`RosError::Name`] for a name ROS would reject.
    pub fn resolve(&self, name: &str) -> Result<String, RosError> {
        let full = resolve_name(&self.name, name)?;
        Ok(self
            .remaps
            .iter()
            .find(|(from, _)| *from == full)
            .map(|(_, to)| to.clone())
            .unwrap_or(full))
    }

    fn ros_name(&self, name: &str) -> Result<Name, RosError> {
        let full = self.resolve(name)?;
        Name::parse(&full).map_err(|e| RosError::Name {
            name: full.clone(),
            reason: e.to_string(),
        })
    }

    /// The DDS topic of `T` on the resolved, remapped `name`.
    fn topic<T: RosType>(&self, name: &str, qos: &QosProfile) -> Result<rustdds::Topic, RosError> {
        let topic_name = self.ros_name(name)?;
        self.node
            .create_topic(&topic_name, message_type::<T>()?, qos)
            .map_err(|source| create_error(name, source))
    }

    /// A publisher of `T` on `name`.
    ///
    /// # Errors
    /// Name or DDS errors.
    pub fn publisher<T: RosType + Message>(
        &mut self,
        name: &str,
        qos: QosProfile,
    ) -> Result<Publisher<T>, RosError> {
        let topic = self.topic::<T>(name, &qos)?;
        self.record(Role::Publishes, name, T::TYPE_NAME, &qos);
        self.node
            .create_publisher(&topic, Some(qos))
            .map_err(|source| create_error(name, source))
    }

    /// A subscription to `T` on `name`.
    ///
    /// # Errors
    /// Name or DDS errors.
    pub fn subscription<T: RosType + Message>(
        &mut self,
        name: &str,
        qos: QosProfile,
    ) -> Result<Subscription<T>, RosError> {
        let topic = self.topic::<T>(name, &qos)?;
        self.record(Role::Subscribes, name, T::TYPE_NAME, &qos);
        self.node
            .create_subscription(&topic, Some(qos))
            .map_err(|source| create_error(name, source))
    }

    /// A server of service `S` on `name` (the "Enhanced" mapping rmw_fastrtps and rclpy use).
    ///
    /// # Errors
    /// Name or DDS errors.
    pub fn server<S>(
        &mut self,
        name: &str,
        qos: QosProfile,
    ) -> Result<Server<S::Request, S::Response>, RosError>
    where
        S: RosService,
        S::Request: Message,
        S::Response: Message,
    {
        let (service_name, type_name) = self.service::<S>(Role::Serves, name, &qos)?;
        self.node
            .create_server::<S::Request, S::Response>(
                ServiceMapping::Enhanced,
                &service_name,
                &type_name,
                qos.clone(),
                qos,
            )
            .map_err(|source| create_error(name, source))
    }

    /// The resolved name and the type of service `S` on `name`, recorded as created with
    /// `role` (a server or a client).
    fn service<S: RosService>(
        &mut self,
        role: Role,
        name: &str,
        qos: &QosProfile,
    ) -> Result<(Name, ServiceTypeName), RosError> {
        let service_name = self.ros_name(name)?;
        let (pkg, ty) = egtqc_msgs::split_type_name(S::TYPE_NAME)
            .ok_or_else(|| RosError::TypeName(S::TYPE_NAME.to_string()))?;
        self.record(role, name, S::TYPE_NAME, qos);
        Ok((service_name, ServiceTypeName::new(pkg, ty)))
    }

    /// A client of service `S` on `name` (the "Enhanced" mapping, as [`RosNode::server`]).
    ///
    /// # Errors
    /// Name or DDS errors.
    pub fn client<S>(
        &mut self,
        name: &str,
        qos: QosProfile,
    ) -> Result<Client<S::Request, S::Response>, RosError>
    where
        S: RosService,
        S::Request: Message,
        S::Response: Message,
    {
        let (service_name, type_name) = self.service::<S>(Role::Calls, name, &qos)?;
        self.node
            .create_client::<S::Request, S::Response>(
                ServiceMapping::Enhanced,
                &service_name,
                &type_name,
                qos.clone(),
                qos,
            )
            .map_err(|source| create_error(name, source))
    }

    /// Whether a server of service `name` has been discovered (its request reader and reply
    /// writer): a request sent before is lost, DDS delivering only to matched readers.
    pub fn service_discovered(&self, name: &str) -> bool {
        let Ok(full) = self.resolve(name) else {
            return false;
        };
        let (request, reply) = (format!("rq{full}Request"), format!("rr{full}Reply"));
        let participant = self.context.domain_participant();
        participant
            .discovered_readers()
            .iter()
            .any(|r| r.subscription_topic_data.topic_name() == &request)
            && participant
                .discovered_writers()
                .iter()
                .any(|w| w.publication_topic_data.topic_name == reply)
    }

    /// Every publisher, subscription and server made with this node so far, with the name
    /// as given: what the nodes' tests compare with their [`crate::endpoints`] lists.
    pub fn created(&self) -> &[Created] {
        &self.created
    }

    fn record(&mut self, role: Role, name: &str, type_name: &'static str, qos: &QosProfile) {
        self.created.push(Created {
            role,
            name: name.to_string(),
            type_name,
            qos: qos.clone(),
        });
    }

    /// Starts the thread that serves parameters and keeps the graph information current.
    /// Call once, after creating the node's entities.
    ///
    /// # Errors
    /// [`RosError::Create`] when a spinner already runs, [`RosError::Thread`] when the
    /// thread cannot be started.
    pub fn start_spinner(&mut self) -> Result<(), RosError> {
        let spinner = self
            .node
            .spinner()
            .map_err(|source| create_error("spinner", source))?;
        let name = self.fully_qualified_name();
        let handle = std::thread::Builder::new()
            .name("ros-spinner".into())
            .spawn(move || {
                if let Err(e) = futures::executor::block_on(spinner.spin()) {
                    tracing::error!("spinner of {name} stopped: {e:?}");
                }
            })
            .map_err(|e| RosError::Thread {
                what: "the ROS spinner",
                source: e,
            })?;
        self.spinner = SpinnerThread(Some(handle));
        Ok(())
    }
}

fn create_error(what: &str, source: ros2_client::CreateError) -> RosError {
    RosError::Create {
        what: what.to_string(),
        source,
    }
}

fn message_type<T: RosType>() -> Result<MessageTypeName, RosError> {
    let (pkg, ty) = egtqc_msgs::split_type_name(T::TYPE_NAME)
        .ok_or_else(|| RosError::TypeName(T::TYPE_NAME.to_string()))?;
    Ok(MessageTypeName::new(pkg, ty))
}

/// ROS name resolution: `~/x` → `<ns>/<node>/x`, `x` → `<ns>/x`, `/x` stays.
fn resolve_name(node: &NodeName, name: &str) -> Result<String, RosError> {
    let bad = |reason: &str| RosError::Name {
        name: name.to_string(),
        reason: reason.to_string(),
    };
    let ns = node.namespace().trim_end_matches('/');
    let full = if let Some(private) = name.strip_prefix("~/") {
        format!("{ns}/{}/{private}", node.base_name())
    } else if name.starts_with('/') {
        name.to_string()
    } else if name == "~" {
        format!("{ns}/{}", node.base_name())
    } else {
        format!("{ns}/{name}")
    };
    if full.len() < 2 || full.ends_with('/') || full.contains("//") {
        return Err(bad("empty name component"));
    }
    let ok = full[1..].split('/').all(|token| {
        token.starts_with(|c: char| c.is_ascii_alphabetic() || c == '_')
            && token.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
            && !token.contains("__")
    });
    if !ok {
        return Err(bad(
            "tokens must be letters, digits and single underscores, not starting with a digit",
        ));
    }
    Ok(full)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Mutex;

    /// Log output of the whole process (RustDDS logs from its own threads too).
    #[derive(Clone, Default)]
    struct Captured(Arc<Mutex<Vec<u8>>>);

    impl std::io::Write for Captured {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            if let Ok(mut v) = self.0.lock() {
                v.extend_from_slice(buf);
            }
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for Captured {
        type Writer = Captured;
        fn make_writer(&'a self) -> Self::Writer {
            self.clone()
        }
    }

    /// A node's entities in the order the nodes hold them: entities first, the node last.
    struct Entities {
        _publisher: Publisher<egtqc_msgs::Float64MultiArray>,
        _subscription: Subscription<egtqc_msgs::Float64MultiArray>,
        _server: Server<egtqc_msgs::TriggerRequest, egtqc_msgs::TriggerResponse>,
        node: RosNode,
    }

    #[test]
    fn parameter_changes_arrive_and_shutdown_is_clean() {
        use tracing_subscriber::layer::SubscriberExt;
        use tracing_subscriber::util::SubscriberInitExt;
        let logs = Captured::default();
        // The binaries' filter, so what is checked is what users would see.
        let filter: tracing_subscriber::filter::Targets = crate::cli::LOG_FILTER.parse().unwrap();
        let installed = tracing_subscriber::fmt()
            .with_writer(logs.clone())
            .with_ansi(false)
            .finish()
            .with(filter)
            .try_init()
            .is_ok();
        let domain = 150 + (std::process::id() % 50) as u16;
        let context = crate::open_context(domain, &crate::Network::Loopback).unwrap();
        let setup = NodeSetup {
            name: "shutdown_test".into(),
            namespace: "/".into(),
            remaps: Vec::new(),
            params: vec![ParamSpec::new("flag", ParameterValue::Boolean(false))],
        };
        let mut node = RosNode::create(&context, setup).unwrap();
        let qos = crate::qos::default_profile();
        let mut entities = Entities {
            _publisher: node.publisher("~/out", qos.clone()).unwrap(),
            _subscription: node.subscription("~/in", qos.clone()).unwrap(),
            _server: node
                .server::<egtqc_msgs::srv::Trigger>("~/go", qos)
                .unwrap(),
            node,
        };
        entities.node.start_spinner().unwrap();
        assert!(entities.node.parameter_changes().is_empty());
        let n = entities.node.node();
        n.set_parameter("flag", ParameterValue::Boolean(true))
            .unwrap();
        assert!(n.set_parameter("flag", ParameterValue::Integer(1)).is_err());
        entities
            .node
            .lock_parameter("flag", "read-only while configured");
        let refused = n.set_parameter("flag", ParameterValue::Boolean(false));
        assert!(
            format!("{refused:?}").contains("read-only while configured"),
            "{refused:?}"
        );
        entities.node.unlock_parameter("flag");
        assert_eq!(
            entities.node.parameter_changes(),
            [ParamChange {
                name: "flag".into(),
                value: ParameterValue::Boolean(true)
            }]
        );
        // Let the spinner start up (it creates its own readers), then shut down.
        std::thread::sleep(Duration::from_millis(300));
        drop(entities);
        drop(context);
        if installed {
            let text = String::from_utf8_lossy(&logs.0.lock().unwrap()).into_owned();
            assert!(!text.contains("Cannot remove"), "{text}");
            assert!(!text.contains("ERROR"), "{text}");
        }
    }

    #[test]
    fn names_resolve_like_rcl() {
        let root = NodeName::new("/", "egtqc_policy").unwrap();
        assert_eq!(
            resolve_name(&root, "~/get_action").unwrap(),
            "/egtqc_policy/get_action"
        );
        assert_eq!(
            resolve_name(&root, "joint_states").unwrap(),
            "/joint_states"
        );
        assert_eq!(resolve_name(&root, "/clock").unwrap(), "/clock");
        let ns = NodeName::new("/robot1", "sim_bridge").unwrap();
        assert_eq!(
            resolve_name(&ns, "~/reset").unwrap(),
            "/robot1/sim_bridge/reset"
        );
        assert_eq!(
            resolve_name(&ns, "joint_states").unwrap(),
            "/robot1/joint_states"
        );
        assert!(resolve_name(&root, "bad name").is_err());
        assert!(resolve_name(&root, "/a//b").is_err());
        assert!(resolve_name(&root, "9lives").is_err());
    }
}
