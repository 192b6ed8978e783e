//! The learner's view of its actors: who sent what, sequence gaps (drops), resends (duplicates).

use std::time::Instant;

use super::report::Refusals;
use run_dir::ActorMark;
use transport::TransportKind;

/// The learner's view of one actor, for drop detection.
#[derive(Debug, Clone)]
pub(crate) struct ActorSeen {
    pub id: u32,
    /// 0 for shared-memory actors; random per process for gRPC actors.
    pub incarnation: u64,
    pub transport: TransportKind,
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
    /// Sequence numbers of this actor's earlier processes (each restart starts again at 0).
    pub earlier_sequences: u64,
    /// Episodes stored after the checkpoint a restarted learner came back from: lost with the
    /// process that stored them (the first gap after a restart).
    pub lost_in_restart: u64,
    /// Restored from a checkpoint, nothing stored since: the next gap is a restart's loss.
    pub restored: bool,
}

impl ActorSeen {
    pub fn restore(m: &ActorMark) -> ActorSeen {
        ActorSeen {
            id: m.id,
            incarnation: m.incarnation,
            transport: m.transport,
            host: String::new(),
            next_sequence: m.next_sequence,
            episodes: m.episodes,
            last_seen: Instant::now(),
            rejected: m.rejected,
            dropped: m.dropped,
            duplicates: m.duplicates,
            earlier_sequences: m.earlier_sequences,
            lost_in_restart: m.lost_in_restart,
            restored: true,
        }
    }

    pub fn mark(&self) -> ActorMark {
        ActorMark {
            id: self.id,
            transport: self.transport,
            incarnation: self.incarnation,
            next_sequence: self.next_sequence,
            earlier_sequences: self.earlier_sequences,
            episodes: self.episodes,
            rejected: self.rejected,
            dropped: self.dropped,
            duplicates: self.duplicates,
            lost_in_restart: self.lost_in_restart,
        }
    }

    /// Every sequence number this actor's processes used is one of: stored, refused, lost in a
    /// gap, lost in a learner restart. (Resent duplicates reuse numbers already counted.)
    pub fn sequences(&self) -> u64 {
        self.earlier_sequences + self.next_sequence
    }
}

/// Counts sequence gaps per actor as drops and returns false for a duplicate (a gRPC actor
/// resending after a reconnect what was already stored). A shared-memory actor whose sequence
/// restarts is a restarted process, not a duplicate.
pub(crate) fn track_actor(
    actors: &mut Vec<ActorSeen>,
    id: u32,
    incarnation: u64,
    transport: TransportKind,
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
                && transport.resends()
                && sequence < a.next_sequence =>
        {
            a.duplicates += 1;
            a.last_seen = Instant::now();
            false
        }
        Some(a) => {
            let same = a.incarnation == incarnation
                && (transport.resends() || sequence >= a.next_sequence);
            // Numbers skipped: a gap in this process, or the first ones of a restarted process
            // (whose numbers start again at 0) that never arrived.
            let gap = if same {
                sequence.saturating_sub(a.next_sequence)
            } else {
                a.earlier_sequences += a.next_sequence;
                sequence
            };
            if a.restored {
                a.lost_in_restart += gap;
            } else {
                refusals.dropped += gap;
                a.dropped += gap;
            }
            a.restored = false;
            // Restored from a checkpoint without one, or restarted elsewhere: where it is now.
            if a.host != host {
                a.host = host.to_string();
            }
            a.incarnation = incarnation;
            a.next_sequence = sequence + 1;
            a.last_seen = Instant::now();
            true
        }
        None => {
            // Its first numbers never arrived (sent to a learner that died, say).
            refusals.dropped += sequence;
            actors.push(ActorSeen {
                id,
                incarnation,
                transport,
                host: host.to_string(),
                next_sequence: sequence + 1,
                episodes: 0,
                last_seen: Instant::now(),
                rejected: 0,
                dropped: sequence,
                duplicates: 0,
                earlier_sequences: 0,
                lost_in_restart: 0,
                restored: false,
            });
            true
        }
    }
}

/// Counts an episode `track_actor` let through as stored (not refused by the replay).
pub(crate) fn count_stored(actors: &mut [ActorSeen], id: u32, transport: TransportKind) {
    if let Some(a) = actors
        .iter_mut()
        .find(|a| a.id == id && a.transport == transport)
    {
        a.episodes += 1;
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
        let mut see = |inc: u64, seq: u64| {
            let fresh = track_actor(
                &mut actors,
                7,
                inc,
                TransportKind::Grpc,
                "h",
                seq,
                &mut refusals,
            );
            if fresh {
                count_stored(&mut actors, 7, TransportKind::Grpc);
            }
            fresh
        };
        assert!(see(1, 0) && see(1, 1) && see(1, 2));
        // A reconnect resends 1 and 2: already stored.
        assert!(!see(1, 1) && !see(1, 2));
        // 3 lost, 4 arrives.
        assert!(see(1, 4));
        // A restarted process (new incarnation) starts again at 0.
        assert!(see(2, 0));
        // Another, whose first two episodes never arrived.
        assert!(see(3, 2));
        let a = &actors[0];
        assert_eq!((a.episodes, a.duplicates, a.dropped), (6, 2, 3));
        assert_eq!(refusals.dropped, 3);
        assert_eq!(a.sequences(), a.episodes + a.dropped);
    }

    #[test]
    fn a_restored_actor_knows_checkpointed_resends_and_counts_what_the_restart_lost() {
        let (mut actors, mut refusals) = (Vec::new(), Refusals::default());
        for seq in 0..10 {
            assert!(track_actor(
                &mut actors,
                3,
                9,
                TransportKind::Grpc,
                "h",
                seq,
                &mut refusals
            ));
            count_stored(&mut actors, 3, TransportKind::Grpc);
        }
        // Checkpointed at 6 stored; 7..9 were stored after it and died with the learner.
        let mut at_checkpoint = actors[0].mark();
        at_checkpoint.next_sequence = 6;
        at_checkpoint.episodes = 6;
        let mut actors = vec![ActorSeen::restore(&at_checkpoint)];
        // The actor resends its unacknowledged 5 (stored before the checkpoint), then goes on at 12.
        assert!(!track_actor(
            &mut actors,
            3,
            9,
            TransportKind::Grpc,
            "h",
            5,
            &mut refusals
        ));
        assert!(track_actor(
            &mut actors,
            3,
            9,
            TransportKind::Grpc,
            "h",
            12,
            &mut refusals
        ));
        count_stored(&mut actors, 3, TransportKind::Grpc);
        let a = &actors[0];
        assert_eq!(
            a.host, "h",
            "a restored actor's host is known again once it delivers"
        );
        assert_eq!(
            (a.episodes, a.duplicates, a.lost_in_restart, a.dropped),
            (7, 1, 6, 0)
        );
        assert_eq!(a.sequences(), a.episodes + a.lost_in_restart + a.dropped);
        assert_eq!(
            refusals.dropped, 0,
            "a restart's loss is not a transport drop"
        );
    }
}
