//! A session on a robot's ROS 2 graph, spoken as rmw_zenoh speaks it
//! ([`claimnav_protocol::ros`]): nodes announced with liveliness tokens, publishers that put
//! CDR payloads with rmw_zenoh's attachment, subscriptions on a topic's data key.
//!
//! A separate Zenoh session from the fleet's: on a robot, the ROS graph is the base's own
//! (rmw_zenoh's router on the robot's PC, `tcp/127.0.0.1:7447` by default) and the fleet is
//! over the building's network. The claims never travel here.

use std::sync::atomic::{AtomicI64, AtomicU64, Ordering};

use crate::error::{Error, Result};
use crate::transport::{NewestSubscription, Subscription, Transport};
use claimnav_protocol::ros::{
    Attachment, Entity, EntityKind, RosMessage, RosNode, RosType, data_key, encode,
};
use zenoh::Session;
use zenoh::liveliness::LivelinessToken;

/// A session on a ROS 2 graph.
#[derive(Debug)]
pub struct RosGraph {
    pub session: Session,
    zid: String,
    zid_bytes: [u8; 16],
    next_id: AtomicU64,
    sent: AtomicU64,
}

/// A publisher on one topic: its data key, GID and sequence numbers.
#[derive(Debug)]
pub struct RosPublisher {
    pub key: String,
    pub ty: RosType,
    gid: [u8; 16],
    seq: AtomicI64,
}

/// A node's liveliness tokens (the node, its publishers and subscriptions): dropped, the node
/// leaves the graph.
#[derive(Debug)]
pub struct NodeTokens(#[allow(dead_code)] Vec<LivelinessToken>);

fn now_ns() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| i64::try_from(d.as_nanos()).unwrap_or(i64::MAX))
}

impl RosGraph {
    /// A peer-mode session with the given endpoints (plain TCP: a robot's ROS graph).
    pub async fn open(t: &Transport) -> Result<Self> {
        let session = crate::transport::open(t, None).await?;
        let zid = session.zid();
        Ok(Self {
            zid: zid.to_string(),
            zid_bytes: zid.to_le_bytes(),
            session,
            next_id: AtomicU64::new(0),
            sent: AtomicU64::new(0),
        })
    }

    fn id(&self) -> u32 {
        self.next_id.fetch_add(1, Ordering::Relaxed) as u32
    }

    /// Announces `node` with a publisher on each of `publishes` and a subscription on each of
    /// `subscribes` (topic names relative to the node's namespace or absolute); the
    /// publishers, in order, and the tokens that keep the node in the graph.
    pub async fn node(
        &self,
        node: &RosNode,
        publishes: &[(&str, RosType)],
        subscribes: &[(&str, RosType)],
    ) -> Result<(Vec<RosPublisher>, NodeTokens)> {
        let node_id = self.id();
        let mut entities = vec![(EntityKind::Node, node_id, None)];
        let mut publishers = Vec::new();
        for (kind, list) in [
            (EntityKind::Publisher, publishes),
            (EntityKind::Subscription, subscribes),
        ] {
            for &(topic, ty) in list {
                let fq = node
                    .topic(topic)
                    .map_err(|e| Error::Argument(e.to_string()))?;
                let id = self.id();
                if kind == EntityKind::Publisher {
                    // Unique per publisher: the session's id with the entity's id in its last
                    // four bytes (rmw_zenoh hashes its token; subscribers only compare GIDs).
                    let mut gid = self.zid_bytes;
                    gid[12..16].copy_from_slice(&id.to_le_bytes());
                    publishers.push(RosPublisher {
                        key: data_key(node.domain, &fq, ty),
                        ty,
                        gid,
                        seq: AtomicI64::new(0),
                    });
                }
                entities.push((kind, id, Some((fq, ty))));
            }
        }
        let mut tokens = Vec::new();
        for (kind, id, topic) in &entities {
            let key = Entity {
                node,
                session_id: &self.zid,
                node_id,
                entity_id: *id,
                kind: *kind,
                topic: topic.as_ref().map(|(t, ty)| (t.as_str(), *ty)),
            }
            .token_key();
            let token = self
                .session
                .liveliness()
                .declare_token(key.clone())
                .await
                .map_err(|e| Error::zenoh(format!("liveliness token {key}"), e))?;
            tokens.push(token);
        }
        Ok((publishers, NodeTokens(tokens)))
    }

    /// Puts `msg` on the publisher's topic, with rmw_zenoh's attachment.
    pub async fn publish<M: RosMessage>(&self, p: &RosPublisher, msg: &M) -> Result<()> {
        debug_assert_eq!(p.ty, M::TYPE);
        let attachment = Attachment {
            sequence_number: p.seq.fetch_add(1, Ordering::Relaxed) + 1,
            source_timestamp_ns: now_ns(),
            source_gid: p.gid,
        };
        self.sent.fetch_add(1, Ordering::Relaxed);
        self.session
            .put(&p.key, encode(msg))
            .attachment(attachment.to_bytes().to_vec())
            .await
            .map_err(|e| Error::zenoh(format!("put {}", p.key), e))
    }

    /// Messages published.
    pub fn sent(&self) -> u64 {
        self.sent.load(Ordering::Relaxed)
    }

    /// Subscribes to a data key, keeping only the newest `capacity` samples.
    pub async fn subscribe_newest(&self, key: &str, capacity: usize) -> Result<NewestSubscription> {
        crate::transport::subscribe_newest(&self.session, key, capacity).await
    }

    /// Subscribes to a data key (a FIFO: read it all the time).
    pub async fn subscribe(&self, key: &str) -> Result<Subscription> {
        crate::transport::subscribe(&self.session, key).await
    }

    pub async fn close(self) {
        let _ = self.session.close().await;
    }
}
