//! A test's ears on one topic: a loopback ros2-client subscription on its own thread that
//! keeps every message with the instant it arrived, so a test can ask afterwards what a node
//! published before, during and after something the test did (a kill, a restart), without
//! the rclpy peer and without reading a bag the node is still writing.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use egtqc_msgs::RosType;
use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::{MessageTypeName, Name, NodeName, NodeOptions, QosProfile};

use crate::{loopback_context, spawn_spinner};

/// Messages of one topic as they arrived, kept by a subscriber thread until dropped.
pub struct Listener<T> {
    heard: Arc<Mutex<Vec<(Instant, T)>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl<T: RosType> Listener<T> {
    /// Subscribes to `topic` on ROS domain `domain` (reliable, volatile, keep-last 10: what
    /// the nodes' publishers offer) and keeps what comes from now on.
    ///
    /// # Panics
    /// When the participant, topic or subscription cannot be made (with why).
    pub fn start(domain: u16, topic: &str) -> Self {
        let heard = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = mpsc::channel();
        let (h, s, name) = (heard.clone(), stop.clone(), topic.to_string());
        let thread = std::thread::spawn(move || {
            let subscription = match subscribe::<T>(domain, &name) {
                Ok(sub) => {
                    let _ = ready_tx.send(Ok(()));
                    sub
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e));
                    return;
                }
            };
            let (sub, _node, _spinner) = subscription;
            while !s.load(Ordering::Relaxed) {
                match sub.take() {
                    Ok(Some((m, _))) => h.lock().unwrap().push((Instant::now(), m)),
                    _ => std::thread::sleep(Duration::from_millis(10)),
                }
            }
            // The subscription before its node.
            drop(sub);
        });
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => panic!("cannot listen to {topic}: {e}"),
            Err(_) => panic!("the listener of {topic} stopped before it started"),
        }
        Self {
            heard,
            stop,
            thread: Some(thread),
        }
    }

    /// Everything heard so far, with when it arrived.
    pub fn heard(&self) -> Vec<(Instant, T)> {
        self.heard.lock().unwrap().clone()
    }

    /// The first message heard at or after `since` that `accept` takes, waiting up to
    /// `limit` for it.
    pub fn wait_for(
        &self,
        since: Instant,
        limit: Duration,
        accept: impl Fn(&T) -> bool,
    ) -> Option<(Instant, T)> {
        let started = Instant::now();
        loop {
            let found = self
                .heard
                .lock()
                .unwrap()
                .iter()
                .find(|(at, m)| *at >= since && accept(m))
                .cloned();
            if found.is_some() || started.elapsed() > limit {
                return found;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl<T> Drop for Listener<T> {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

type Subscribed<T> = (
    ros2_client::Subscription<T>,
    ros2_client::Node,
    JoinHandle<()>,
);

/// The subscription, its node and the node's spinner (the node must outlive the
/// subscription's use, hence returned with it).
fn subscribe<T: RosType>(domain: u16, topic: &str) -> Result<Subscribed<T>, String> {
    let (pkg, ty) = egtqc_msgs::split_type_name(T::TYPE_NAME)
        .ok_or_else(|| format!("bad type name {}", T::TYPE_NAME))?;
    let ctx = loopback_context(domain).map_err(|e| e.to_string())?;
    // One node per listener, named after its topic (node names take [A-Za-z0-9_]).
    let node_name: String = topic
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let mut node = ctx
        .new_node(
            NodeName::new("/egtqc_tests", &format!("listen{node_name}"))
                .map_err(|e| format!("{e:?}"))?,
            NodeOptions::new(),
        )
        .map_err(|e| format!("{e:?}"))?;
    let qos = QosProfile::publisher_default()
        .reliability_reliable(WhenFull::DEFAULT)
        .durability(Durability::Volatile)
        .history(History::KeepLast { depth: 10 });
    let name = Name::parse(topic).map_err(|e| format!("{e:?}"))?;
    let topic = node
        .create_topic(&name, MessageTypeName::new(pkg, ty), &qos)
        .map_err(|e| format!("{e:?}"))?;
    let sub = node
        .create_subscription::<T>(&topic, None)
        .map_err(|e| format!("{e:?}"))?;
    let spinner = spawn_spinner(&mut node).map_err(|e| e.to_string())?;
    Ok((sub, node, spinner))
}
