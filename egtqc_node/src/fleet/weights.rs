//! Policy versions on the wire, without I/O: a [`Snapshot`] becomes the chunks of one
//! `egtqc_msgs/PolicyWeights` version ([`encode`]), and an edge joins them back
//! ([`Reassembler`]) into the snapshot it serves, refusing another task's, a torn or
//! mismatched one, and weights of other network shapes, each with its reason.
//!
//! The payload is a safetensors file, so a version is self-describing and a saved one reads
//! in any safetensors tool: `actor` and `critic` (the networks' flat parameters, F32), and
//! `log_alpha` (F32), `gamma` and `velocity` (F64), then the input statistics when the policy
//! normalizes (`normalize.*`, F64, as in a checkpoint). The target critics stay with the
//! learner: an edge serves, it does not roll back (the learner decides for the fleet).

use std::collections::BTreeMap;

use egtqc_core::actor::Actor;
use egtqc_core::hash::fnv1a;
use egtqc_core::nn::Ensemble;
use egtqc_core::normalize::ObsNormalizer;
use egtqc_msgs::PolicyWeights;
use safetensors::tensor::{Dtype, SafeTensors, TensorView};

use crate::policy::Snapshot;

/// Chunks are this large (the last one shorter) unless a version would need more than
/// [`MAX_CHUNKS`] of them.
pub const CHUNK_BYTES: usize = 256 * 1024;
/// The chunk size under DDS Security: small enough that no sample is fragmented. RustDDS
/// 0.15.1 does not deliver fragmented samples to secured readers ("Could not find a remote
/// EndpointCryptoHandle"; BENCHMARKS.md, "A fleet"), and 1 KiB of data with the chunk's
/// fields and the secure submessage's overhead fits one datagram.
pub const SECURE_CHUNK_BYTES: usize = 1024;
/// The most chunks a version has.
pub const MAX_CHUNKS: usize = 4096;

/// The chunk size a fleet uses: [`SECURE_CHUNK_BYTES`] when the environment asks for DDS
/// Security (`ROS_SECURITY_ENABLE=true`), else [`CHUNK_BYTES`]. Every process of a fleet
/// runs secured or none does, so learner and edges agree.
pub fn chunk_bytes() -> usize {
    match egtqc_ros::security::from_env() {
        Ok(Some(_)) => SECURE_CHUNK_BYTES,
        _ => CHUNK_BYTES,
    }
}

/// How many chunks a version of `snapshot`'s networks has at `chunk_bytes`: the depth the
/// weights topic's history needs on both sides, so that a late edge finds a whole version in
/// the learner's transient-local history and a burst of chunks fits an edge's reader.
pub fn chunks_per_version(snapshot: &Snapshot, chunk_bytes: usize) -> usize {
    let len = payload(snapshot).len();
    len.div_ceil(chunk_size(len, chunk_bytes)).max(1)
}

fn chunk_size(len: usize, chunk_bytes: usize) -> usize {
    chunk_bytes.max(len.div_ceil(MAX_CHUNKS)).max(1)
}

/// Why an edge refused a version (or one of its chunks).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WeightsError {
    /// Weights for another task than the edge serves.
    #[error("weights for task `{got}`, this edge serves `{expected}`")]
    ForeignTask {
        /// The chunk's task.
        got: String,
        /// The edge's.
        expected: String,
    },
    /// A chunk whose place or count makes no sense, or that contradicts its version's others.
    #[error("malformed chunk {chunk}/{chunks} of version {version}: {reason}")]
    Malformed {
        /// The version.
        version: u64,
        /// The chunk's place.
        chunk: u32,
        /// Its count.
        chunks: u32,
        /// What is wrong.
        reason: &'static str,
    },
    /// The joined chunks do not hash to the version's checksum.
    #[error("version {version}: payload checksum {got:016x}, the version says {expected:016x}")]
    Checksum {
        /// The version.
        version: u64,
        /// What the joined chunks hash to.
        got: u64,
        /// What the chunks carry.
        expected: u64,
    },
    /// A payload that is not the weights of the served networks (another interface, other
    /// hidden sizes, a missing tensor).
    #[error("version {version} does not fit the served policy: {reason}")]
    Interface {
        /// The version.
        version: u64,
        /// What does not fit.
        reason: String,
    },
}

/// The chunks of `snapshot` as version `snapshot.version` of `task`'s policy, made by the
/// learner process `learner`, of `chunk_bytes` each (see [`chunk_bytes`]).
pub fn encode(
    snapshot: &Snapshot,
    task: &str,
    learner: &str,
    chunk_bytes: usize,
) -> Vec<PolicyWeights> {
    let payload = payload(snapshot);
    let size = chunk_size(payload.len(), chunk_bytes);
    let parts: Vec<&[u8]> = if payload.is_empty() {
        vec![&[]]
    } else {
        payload.chunks(size).collect()
    };
    let chunks = parts.len() as u32;
    let checksum = fnv1a(&payload);
    parts
        .into_iter()
        .enumerate()
        .map(|(i, data)| PolicyWeights {
            task: task.to_string(),
            learner: learner.to_string(),
            version: snapshot.version,
            epoch: snapshot.epoch,
            checksum,
            chunk: i as u32,
            chunks,
            data: data.to_vec(),
        })
        .collect()
}

fn bytes_f32(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn bytes_f64(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// The safetensors bytes of the module doc.
fn payload(s: &Snapshot) -> Vec<u8> {
    let mut owned: Vec<(String, Dtype, Vec<u8>, usize)> = vec![
        (
            "actor".into(),
            Dtype::F32,
            bytes_f32(s.actor.net().params()),
            s.actor.net().params().len(),
        ),
        (
            "critic".into(),
            Dtype::F32,
            bytes_f32(s.critic.params()),
            s.critic.params().len(),
        ),
        ("log_alpha".into(), Dtype::F32, bytes_f32(&[s.log_alpha]), 1),
        ("gamma".into(), Dtype::F64, bytes_f64(&[s.gamma]), 1),
        ("velocity".into(), Dtype::F64, bytes_f64(&[s.velocity]), 1),
    ];
    for stat in s.normalizer.iter().flat_map(ObsNormalizer::tensors) {
        let n = stat.values.len();
        owned.push((stat.name, Dtype::F64, bytes_f64(&stat.values), n));
    }
    let views: Vec<(String, TensorView<'_>)> = owned
        .iter()
        .map(|(name, dtype, data, n)| {
            let view =
                TensorView::new(*dtype, vec![*n], data).expect("sizes match by construction");
            (name.clone(), view)
        })
        .collect();
    safetensors::serialize(views, None).expect("in-memory serialization cannot fail")
}

/// A version being joined.
struct Partial {
    learner: String,
    version: u64,
    epoch: u64,
    checksum: u64,
    parts: Vec<Option<Vec<u8>>>,
}

/// An edge's side: joins the chunks of the newest version and rebuilds its snapshot.
pub struct Reassembler {
    task: String,
    /// The learner of the version served (empty: the checkpoint's own weights).
    learner: String,
    /// The newest version handed out (older ones of the same learner are ignored).
    served: u64,
    partial: Option<Partial>,
}

impl Reassembler {
    /// For an edge serving `task`, whose policy is at version `served`.
    pub fn new(task: &str, served: u64) -> Self {
        Self {
            task: task.to_string(),
            learner: String::new(),
            served,
            partial: None,
        }
    }

    /// The newest version handed out.
    pub fn served(&self) -> u64 {
        self.served
    }

    /// The learner it came from (empty before the first).
    pub fn learner(&self) -> &str {
        &self.learner
    }

    /// Takes a chunk; `like` is the snapshot served now (its shapes and normalization are
    /// what the new weights must fit). Returns the new snapshot when this chunk completes a
    /// version newer than the served one, or any version of another learner than the served
    /// one's (a learner that started again counts from 1 again); `Ok(None)` while one is
    /// incomplete or for a chunk of an old version (a late edge sees the history of the
    /// topic).
    ///
    /// # Errors
    /// [`WeightsError`]: the chunk or its version is refused (and a refused version is
    /// dropped whole).
    pub fn offer(
        &mut self,
        chunk: PolicyWeights,
        like: &Snapshot,
    ) -> Result<Option<Snapshot>, WeightsError> {
        if chunk.task != self.task {
            return Err(WeightsError::ForeignTask {
                got: chunk.task,
                expected: self.task.clone(),
            });
        }
        let malformed = |reason| WeightsError::Malformed {
            version: chunk.version,
            chunk: chunk.chunk,
            chunks: chunk.chunks,
            reason,
        };
        if chunk.chunks == 0 || chunk.chunk >= chunk.chunks || chunk.chunks as usize > MAX_CHUNKS {
            return Err(malformed("its place is outside its count"));
        }
        let same_learner = chunk.learner == self.learner;
        if same_learner && chunk.version <= self.served {
            return Ok(None);
        }
        let fresh = self
            .partial
            .as_ref()
            .is_none_or(|p| p.learner != chunk.learner || chunk.version > p.version);
        if fresh {
            self.partial = Some(Partial {
                learner: chunk.learner.clone(),
                version: chunk.version,
                epoch: chunk.epoch,
                checksum: chunk.checksum,
                parts: vec![None; chunk.chunks as usize],
            });
        }
        let Some(partial) = self
            .partial
            .as_mut()
            .filter(|p| p.version == chunk.version && p.learner == chunk.learner)
        else {
            return Ok(None); // a chunk of a version older than the one being joined
        };
        if partial.parts.len() != chunk.chunks as usize
            || partial.checksum != chunk.checksum
            || partial.epoch != chunk.epoch
        {
            self.partial = None;
            return Err(malformed("it contradicts the version's other chunks"));
        }
        partial.parts[chunk.chunk as usize] = Some(chunk.data);
        if partial.parts.iter().any(Option::is_none) {
            return Ok(None);
        }
        let partial = self.partial.take().expect("checked above");
        let payload: Vec<u8> = partial.parts.into_iter().flatten().flatten().collect();
        let got = fnv1a(&payload);
        if got != partial.checksum {
            return Err(WeightsError::Checksum {
                version: partial.version,
                got,
                expected: partial.checksum,
            });
        }
        let snapshot = decode(&payload, like, partial.version, partial.epoch)?;
        self.served = partial.version;
        self.learner = partial.learner;
        Ok(Some(snapshot))
    }
}

/// The snapshot of `payload`, shaped like `like`.
fn decode(
    payload: &[u8],
    like: &Snapshot,
    version: u64,
    epoch: u64,
) -> Result<Snapshot, WeightsError> {
    let unfit = |reason: String| WeightsError::Interface { version, reason };
    let file =
        SafeTensors::deserialize(payload).map_err(|e| unfit(format!("not safetensors: {e}")))?;
    let mut named: BTreeMap<String, (Dtype, Vec<u8>)> = BTreeMap::new();
    for (name, view) in file.tensors() {
        named.insert(name, (view.dtype(), view.data().to_vec()));
    }
    let f32s = |name: &str, len: usize| -> Result<Vec<f32>, WeightsError> {
        match named.get(name) {
            Some((Dtype::F32, data)) if data.len() == 4 * len => Ok(data
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
                .collect()),
            Some((dtype, data)) => Err(unfit(format!(
                "`{name}` is {dtype:?} of {} bytes, the served one F32 of {}",
                data.len(),
                4 * len
            ))),
            None => Err(unfit(format!("no `{name}`"))),
        }
    };
    let f64s = |name: &str| -> Option<Vec<f64>> {
        match named.get(name) {
            Some((Dtype::F64, data)) if data.len() % 8 == 0 => Some(
                data.chunks_exact(8)
                    .map(|b| f64::from_le_bytes(b.try_into().expect("8 bytes")))
                    .collect(),
            ),
            _ => None,
        }
    };
    let scalar = |name: &str| -> Result<f64, WeightsError> {
        match f64s(name).as_deref() {
            Some([x]) => Ok(*x),
            _ => Err(unfit(format!("no F64 scalar `{name}`"))),
        }
    };
    let actor_shape = like.actor.net().shape().clone();
    let actor = f32s("actor", actor_shape.param_count())?;
    let critic_shape = like.critic.shape().clone();
    let critic = Ensemble::from_params(
        critic_shape.clone(),
        f32s("critic", critic_shape.param_count())?,
    );
    let log_alpha = f32s("log_alpha", 1)?[0];
    let normalizer = match (
        &like.normalizer,
        named.keys().any(|k| k.starts_with("normalize.")),
    ) {
        (None, false) => None,
        (Some(n), true) => Some(
            ObsNormalizer::from_tensors(*n.config(), n.obs_dim(), Some(n.goal_dim()), f64s)
                .map_err(|e| unfit(e.to_string()))?,
        ),
        (None, true) => {
            return Err(unfit(
                "it normalizes its input, the served policy does not".into(),
            ))
        }
        (Some(_), false) => {
            return Err(unfit(
                "the served policy normalizes its input, it does not".into(),
            ))
        }
    };
    let all_finite =
        actor.iter().chain(critic.params()).all(|x| x.is_finite()) && log_alpha.is_finite();
    if !all_finite {
        return Err(unfit("it holds non-finite weights".into()));
    }
    Ok(Snapshot {
        actor: Actor::from_net(
            Ensemble::from_params(actor_shape, actor),
            like.actor.act_dim(),
        ),
        critic_target: critic.clone(),
        critic,
        log_alpha,
        gamma: scalar("gamma")?,
        velocity: scalar("velocity")?,
        version,
        epoch,
        normalizer,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use egtqc_core::normalize::NormalizeConfig;
    use egtqc_core::rng::Rng;
    use egtqc_core::{Learner, LearnerConfig};

    fn config(hidden: usize) -> LearnerConfig {
        LearnerConfig {
            actor_hidden: vec![hidden, hidden],
            critic_hidden: vec![hidden, hidden],
            critics: 2,
            atoms: 5,
            drop_per_net: 1,
            ..LearnerConfig::default()
        }
    }

    /// A snapshot of a small learner (3 inputs, 1 action), with input statistics if asked.
    fn snapshot(seed: u64, version: u64, hidden: usize, normalized: bool) -> Snapshot {
        let mut rng = Rng::seed_from_u64(seed);
        let mut learner = Learner::new(config(hidden), 3, 1, &mut rng).unwrap();
        if normalized {
            let mut n = ObsNormalizer::new(NormalizeConfig::default(), 3, None);
            n.observe(&[1.0, 2.0, 3.0], None);
            n.observe(&[2.0, 0.0, 1.0], None);
            learner.set_normalizer(Some(n)).unwrap();
        }
        Snapshot::of(&learner, version)
    }

    fn same(a: &Snapshot, b: &Snapshot) {
        assert_eq!(a.actor.net().params(), b.actor.net().params());
        assert_eq!(a.critic.params(), b.critic.params());
        assert_eq!(
            (a.log_alpha, a.gamma, a.velocity, a.version, a.epoch),
            (b.log_alpha, b.gamma, b.velocity, b.version, b.epoch)
        );
        assert_eq!(a.normalizer, b.normalizer);
    }

    fn join(chunks: Vec<PolicyWeights>, r: &mut Reassembler, like: &Snapshot) -> Option<Snapshot> {
        let mut done = None;
        for c in chunks {
            if let Some(s) = r.offer(c, like).unwrap() {
                assert!(done.is_none(), "one version, handed out once");
                done = Some(s);
            }
        }
        done
    }

    #[test]
    fn a_version_goes_through_its_chunks_bit_for_bit() {
        for normalized in [false, true] {
            let served = snapshot(1, 1, 16, normalized);
            let new = snapshot(2, 7, 16, normalized);
            let chunks = encode(&new, "test:task", "L1", CHUNK_BYTES);
            assert_eq!(chunks.len(), 1, "a small policy is one chunk");
            let mut r = Reassembler::new("test:task", 1);
            let got = join(chunks, &mut r, &served).expect("complete");
            same(&got, &new);
            assert_eq!(r.served(), 7);
        }
    }

    #[test]
    fn a_large_version_is_chunked_and_joins_in_any_order_once() {
        let served = snapshot(1, 1, 400, false);
        let new = snapshot(2, 3, 400, false);
        let mut chunks = encode(&new, "t", "L1", CHUNK_BYTES);
        assert!(
            chunks.len() > 2 && chunks.len() <= MAX_CHUNKS,
            "{} chunks",
            chunks.len()
        );
        assert!(chunks.iter().all(|c| c.data.len() <= CHUNK_BYTES));
        assert_eq!(chunks.len(), chunks_per_version(&new, CHUNK_BYTES));
        // Secured, no chunk is fragmented: a thousand and more of 1 KiB.
        let small = encode(&new, "t", "L1", SECURE_CHUNK_BYTES);
        assert!(small.iter().all(|c| c.data.len() <= SECURE_CHUNK_BYTES));
        assert_eq!(small.len(), chunks_per_version(&new, SECURE_CHUNK_BYTES));
        let mut r = Reassembler::new("t", 1);
        same(&join(small, &mut r, &served).unwrap(), &new);
        chunks.reverse();
        // The history of a transient-local topic (the last MAX_CHUNKS chunks): the previous
        // version's tail comes first.
        let previous = encode(&snapshot(3, 2, 400, false), "t", "L1", CHUNK_BYTES);
        let mut history = previous[previous.len() - 2..].to_vec();
        history.extend(chunks.clone());
        let mut r = Reassembler::new("t", 1);
        same(&join(history, &mut r, &served).unwrap(), &new);
        // Delivered again: nothing new.
        assert!(join(chunks, &mut r, &served).is_none());
    }

    #[test]
    fn foreign_torn_and_misfitting_weights_are_refused_by_reason() {
        let served = snapshot(1, 1, 16, false);
        let mut r = Reassembler::new("dmc:walker-walk", 1);
        let chunk = encode(&snapshot(2, 2, 16, false), "fetch:reach", "L1", CHUNK_BYTES).remove(0);
        assert!(matches!(
            r.offer(chunk, &served),
            Err(WeightsError::ForeignTask { .. })
        ));
        let mut torn = encode(
            &snapshot(2, 2, 16, false),
            "dmc:walker-walk",
            "L1",
            CHUNK_BYTES,
        )
        .remove(0);
        torn.data[40] ^= 1;
        assert!(matches!(
            r.offer(torn, &served),
            Err(WeightsError::Checksum { version: 2, .. })
        ));
        let mut outside = encode(
            &snapshot(2, 3, 16, false),
            "dmc:walker-walk",
            "L1",
            CHUNK_BYTES,
        )
        .remove(0);
        outside.chunk = 1;
        assert!(matches!(
            r.offer(outside, &served),
            Err(WeightsError::Malformed { .. })
        ));
        let wider = encode(
            &snapshot(2, 4, 32, false),
            "dmc:walker-walk",
            "L1",
            CHUNK_BYTES,
        )
        .remove(0);
        let e = r.offer(wider, &served).unwrap_err();
        assert!(e.to_string().contains("`actor`"), "{e}");
        let normalized = encode(
            &snapshot(2, 5, 16, true),
            "dmc:walker-walk",
            "L1",
            CHUNK_BYTES,
        )
        .remove(0);
        let e = r.offer(normalized, &served).unwrap_err();
        assert!(e.to_string().contains("normalizes"), "{e}");
        assert_eq!(r.served(), 1, "nothing refused is served");
        // The next good version still goes through.
        let good = encode(
            &snapshot(2, 6, 16, false),
            "dmc:walker-walk",
            "L1",
            CHUNK_BYTES,
        );
        assert_eq!(join(good, &mut r, &served).unwrap().version, 6);
    }

    #[test]
    fn a_learner_that_started_again_is_served_from_its_first_version() {
        let served = snapshot(1, 1, 16, false);
        let mut r = Reassembler::new("t", 1);
        let v9 = encode(&snapshot(2, 9, 16, false), "t", "first", CHUNK_BYTES);
        assert_eq!(join(v9, &mut r, &served).unwrap().version, 9);
        let old = encode(&snapshot(3, 4, 16, false), "t", "first", CHUNK_BYTES);
        assert!(join(old, &mut r, &served).is_none(), "older, same learner");
        let again = encode(&snapshot(4, 2, 16, false), "t", "second", CHUNK_BYTES);
        assert_eq!(join(again, &mut r, &served).unwrap().version, 2);
        assert_eq!((r.learner(), r.served()), ("second", 2));
    }

    #[test]
    fn non_finite_weights_are_refused() {
        let served = snapshot(1, 1, 16, false);
        let mut bad = snapshot(2, 2, 16, false);
        bad.actor.net_mut().params_mut()[0] = f32::NAN;
        let mut r = Reassembler::new("t", 1);
        let e = r
            .offer(encode(&bad, "t", "L1", CHUNK_BYTES).remove(0), &served)
            .unwrap_err();
        assert!(e.to_string().contains("non-finite"), "{e}");
    }
}
