//! Test-side Rust participants: loopback-only contexts, node spinners, per-test domains.

use std::future::Future;
use std::net::Ipv4Addr;
use std::thread::JoinHandle;
use std::time::Duration;

use ros2_client::{Context, Node};
use rustdds::DomainParticipantBuilder;

/// Why a test-side participant or spinner could not be made.
#[derive(Debug, thiserror::Error)]
pub enum DdsError {
    #[error("could not create the DDS participant on domain {domain_id}")]
    Participant {
        domain_id: u16,
        source: rustdds::dds::CreateError,
    },
    #[error("could not create the ros2-client context: {0:?}")]
    Context(ros2_client::ros2::CreateError),
    #[error("could not create the node's spinner: {0:?}")]
    Spinner(ros2_client::ros2::CreateError),
    #[error("could not start the spinner thread: {0}")]
    Thread(std::io::Error),
}

/// A ros2-client context whose participant only uses (and advertises) 127.0.0.1, so a test
/// never sends DDS traffic off the host.
pub fn loopback_context(domain_id: u16) -> Result<Context, DdsError> {
    let participant = DomainParticipantBuilder::new(domain_id)
        .with_only_networks([Ipv4Addr::LOCALHOST])
        .build()
        .map_err(|source| DdsError::Participant { domain_id, source })?;
    Context::from_domain_participant(participant).map_err(DdsError::Context)
}

/// Runs `node`'s spinner on its own thread until the node is dropped. The spinner is what
/// feeds ros2-client's graph view (publisher/subscriber counts) and answers the parameter
/// services, so every test node needs one.
pub fn spawn_spinner(node: &mut Node) -> Result<JoinHandle<()>, DdsError> {
    let spinner = node.spinner().map_err(DdsError::Spinner)?;
    std::thread::Builder::new()
        .name("ros2-spinner".into())
        .spawn(move || {
            if let Err(e) = futures::executor::block_on(spinner.spin()) {
                tracing::warn!("spinner stopped: {e:?}");
            }
        })
        .map_err(DdsError::Thread)
}

/// Runs `future` to completion on this thread, or gives up after `limit` (`None`): the
/// ros2-client waits (`wait_for_service`, `wait_for_subscription`, ...) never end on their
/// own when the peer is missing, and a test must fail rather than hang.
pub fn block_on_timeout<F: Future>(future: F, limit: Duration) -> Option<F::Output> {
    let (tx, rx) = futures::channel::oneshot::channel::<()>();
    std::thread::spawn(move || {
        std::thread::sleep(limit);
        let _ = tx.send(());
    });
    futures::executor::block_on(async {
        futures::pin_mut!(future);
        match futures::future::select(future, rx).await {
            futures::future::Either::Left((value, _)) => Some(value),
            futures::future::Either::Right(_) => None,
        }
    })
}

/// A ROS domain id in 1..=100 for test number `salt` of this process: derived from the
/// process id so concurrently running test binaries (and the tests of one binary, each with
/// its own `salt`) land on different domains.
pub fn test_domain_id(salt: u16) -> u16 {
    let pid = std::process::id();
    let mixed = pid
        .wrapping_mul(31)
        .wrapping_add(u32::from(salt).wrapping_mul(7));
    1 + (mixed % 100) as u16
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_on_timeout_returns_value_or_gives_up() {
        assert_eq!(
            block_on_timeout(async { 7 }, Duration::from_secs(5)),
            Some(7)
        );
        let never = futures::future::pending::<()>();
        let started = std::time::Instant::now();
        assert_eq!(block_on_timeout(never, Duration::from_millis(50)), None);
        assert!(started.elapsed() >= Duration::from_millis(50));
    }

    #[test]
    fn domain_ids_stay_in_range_and_differ_per_salt() {
        let ids: Vec<u16> = (0..10).map(test_domain_id).collect();
        assert!(ids.iter().all(|d| (1..=100).contains(d)));
        let mut unique = ids.clone();
        unique.sort_unstable();
        unique.dedup();
        assert_eq!(unique.len(), ids.len(), "{ids:?}");
    }
}
