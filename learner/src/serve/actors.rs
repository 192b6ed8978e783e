//! The learner's view of its actors: who sent what, sequence gaps (drops), resends (duplicates).

use std::time::Instant;

use super::Refusals;

/// The learner's view of one actor, for drop detection.
#[derive(Debug, Clone)]
pub(crate) struct ActorSeen {
    pub id: u32,
    /// 0 for shared-memory actors; random per process for gRPC actors.
    pub incarnation: u64,
    pub transport: &'static str,
    pub host: String,
    pub next_sequence: u64,
    pub episodes: u64,
    pub last_seen: Instant,
    /// Episodes of this actor refused (gRPC actors; a malformed shared-memory record names no
    /// actor reliably) and lost (sequence gaps).
    pub rejected: u64,
    pub dropped: u64,
    /// Episodes resent after a reconnect that were already stored: acknowledged, not stored.
    pub duplicates: u64,
}

/// Counts sequence gaps per actor as drops and returns false for a duplicate (a gRPC actor
/// resending after a reconnect what was already stored). A shared-memory actor whose sequence
/// restarts is a restarted process, not a duplicate.
pub(crate) fn track_actor(
    actors: &mut Vec<ActorSeen>,
    id: u32,
    incarnation: u64,
    transport: &'static str,
    host: &str,
    sequence: u64,
    refusals: &mut Refusals,
) -> bool {
    match actors
        .iter_mut()
        .find(|a| a.id == id && a.transport == transport)
    {
        Some(a)
            if a.incarnation == incarnation
                && transport == "grpc"
                && sequence < a.next_sequence =>
        {
            a.duplicates += 1;
            a.last_seen = Instant::now();
            false
        }
        Some(a) => {
            if a.incarnation == incarnation && sequence > a.next_sequence {
                refusals.dropped += sequence - a.next_sequence;
                a.dropped += sequence - a.next_sequence;
            }
            a.incarnation = incarnation;
            a.next_sequence = sequence + 1;
            a.episodes += 1;
            a.last_seen = Instant::now();
            true
        }
        None => {
            actors.push(ActorSeen {
                id,
                incarnation,
                transport,
                host: host.to_string(),
                next_sequence: sequence + 1,
                episodes: 1,
                last_seen: Instant::now(),
                rejected: 0,
                dropped: 0,
                duplicates: 0,
            });
            true
        }
    }
}

/// Episodes stored per actor id (an id seen over both transports is summed), for the epoch-end
/// weights record.
pub(crate) fn list_actor_episodes(
    actors: &[ActorSeen],
    out: &mut Vec<transport::wire::ActorEpisodes>,
) {
    out.clear();
    for a in actors {
        match out.iter_mut().find(|e| e.actor_id == a.id) {
            Some(e) => e.episodes += a.episodes,
            None => out.push(transport::wire::ActorEpisodes {
                actor_id: a.id,
                episodes: a.episodes,
            }),
        }
    }
    out.sort_by_key(|e| e.actor_id);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_resent_episode_is_a_counted_duplicate_and_a_gap_a_drop() {
        let (mut actors, mut refusals) = (Vec::new(), Refusals::default());
        let mut see =
            |inc: u64, seq: u64| track_actor(&mut actors, 7, inc, "grpc", "h", seq, &mut refusals);
        assert!(see(1, 0) && see(1, 1) && see(1, 2));
        // A reconnect resends 1 and 2: already stored.
        assert!(!see(1, 1) && !see(1, 2));
        // 3 lost, 4 arrives.
        assert!(see(1, 4));
        // A restarted process (new incarnation) starts again at 0.
        assert!(see(2, 0));
        let a = &actors[0];
        assert_eq!((a.episodes, a.duplicates, a.dropped), (5, 2, 1));
        assert_eq!(refusals.dropped, 1);
    }
}
