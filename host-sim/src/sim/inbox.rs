//! The channel's deliveries into the receivers' inboxes for the next tick.

use civs_firmware::messages::Bsm;

use crate::channel::MessageKind;
use crate::tick::{Aired, PerStation, StationIndex};
use crate::world::Agent;

use super::obu::own_bsm;

/// What a station's OBU was handed by the channel last tick.
#[derive(Default)]
pub(super) struct Inbox {
    /// BSMs delivered to it (filled only if its protocol reads them).
    pub(super) bsms: Vec<Bsm>,
    /// The CPMs delivered to it (likewise), in the order received: their senders, as last tick's
    /// stations (a CPM is kilobytes and hundreds arrive, so the OBU is handed references into
    /// last tick's decisions, which the simulator keeps for one tick, not copies).
    pub(super) cpms: Vec<StationIndex>,
    /// Bits it received from other stations (for ψ).
    pub(super) received_bits: u64,
}

/// One station's side of [`deliver`]: its inbox, and whether its protocol reads the messages.
pub(super) struct Receiver<'v> {
    pub(super) inbox: &'v mut Inbox,
    pub(super) reads: bool,
}

/// Turn the tick's deliveries into next tick's inboxes: the bits each station received (for ψ)
/// and, for protocols that read them, the messages (a CPM as its sender's station).
/// `receivers` and `connected` (each station's agent, for its BSM) are the record's stations.
pub(super) fn deliver(
    mut receivers: PerStation<Receiver<'_>>,
    connected: &PerStation<&Agent>,
    aired: Aired<'_>,
) {
    let record = aired.record;
    let t = record.tick();
    for (i, r) in receivers.indexed_mut() {
        r.inbox.bsms.clear();
        r.inbox.cpms.clear();
        r.inbox.received_bits = aired.received_bits(i);
    }
    if !receivers.iter().any(|r| r.reads) {
        return;
    }
    // In message order; a CPM is recorded as its sender (a few bytes), not copied.
    for (message, receptions) in aired.messages() {
        let bsm = match message.kind {
            MessageKind::Bsm => connected.get(message.from).map(|a| own_bsm(a, t)),
            MessageKind::Cpm => None,
        };
        for delivery in receptions {
            let rx = delivery.station();
            if !delivery.delivered() || rx == message.from {
                continue;
            }
            let Some(receiver) = receivers.get_mut(rx).filter(|r| r.reads) else {
                continue;
            };
            match (message.kind, bsm) {
                (MessageKind::Bsm, Some(bsm)) => receiver.inbox.bsms.push(bsm),
                (MessageKind::Bsm, None) => {}
                (MessageKind::Cpm, _) => receiver.inbox.cpms.push(message.from),
            }
        }
    }
}
