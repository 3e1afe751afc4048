//! The channel's deliveries into the receivers' inboxes for the next tick.

use civs_firmware::messages::{Bsm, Cpm};
use rayon::prelude::*;

use crate::channel::MessageKind;
use crate::tick::{Aired, PerStation};
use crate::world::Agent;

use super::obu::own_bsm;

/// What a station's OBU was handed by the channel last tick.
#[derive(Default)]
pub(super) struct Inbox {
    /// BSMs delivered to it (filled only if its protocol reads them).
    pub(super) bsms: Vec<Bsm>,
    /// CPMs delivered to it (likewise).
    pub(super) cpms: Vec<Cpm>,
    /// Bits it received from other stations (for ψ).
    pub(super) received_bits: u64,
}

/// One station's side of [`deliver`]: its inbox, and whether its protocol reads the messages.
pub(super) struct Receiver<'v> {
    pub(super) inbox: &'v mut Inbox,
    pub(super) reads: bool,
}

/// Turn the tick's deliveries into next tick's inboxes: the bits each station received (for ψ)
/// and, for protocols that read them, the messages. `receivers`, `connected` (each station's
/// agent, for its BSM) and `sent` (each station's CPM) are the record's stations.
pub(super) fn deliver(
    mut receivers: PerStation<Receiver<'_>>,
    connected: &PerStation<&Agent>,
    sent: &PerStation<Option<&Cpm>>,
    aired: Aired<'_>,
) {
    let record = aired.record;
    let t = record.tick;
    for (i, r) in receivers.indexed_mut() {
        r.inbox.bsms.clear();
        r.inbox.received_bits = aired.received_bits(i);
    }
    if !receivers.iter().any(|r| r.reads) {
        receivers.iter_mut().for_each(|r| r.inbox.cpms.clear());
        return;
    }
    // Which messages each receiver gets, in message order (serial and cheap); then the
    // receivers copy theirs in parallel (a CPM is kilobytes, and hundreds arrive).
    let mut inboxes: PerStation<Vec<u32>> = receivers.map(|_| Vec::new());
    for (k, (message, receptions)) in aired.messages().enumerate() {
        for delivery in receptions {
            let rx = delivery.station();
            if !delivery.delivered()
                || rx == message.from
                || !receivers.get(rx).is_some_and(|r| r.reads)
            {
                continue;
            }
            if let Some(inbox) = inboxes.get_mut(rx) {
                inbox.push(k as u32);
            }
        }
    }
    let fill = |(receiver, messages): (Receiver<'_>, Vec<u32>)| {
        let inbox = receiver.inbox;
        // Last tick's CPMs are overwritten in place: a CPM's list has room for 64 objects
        // and carries a few, and a clone would copy all of the room.
        let mut cpms = 0;
        for k in messages {
            let Some(message) = record.messages.get(k as usize) else {
                continue;
            };
            match message.kind {
                MessageKind::Bsm => {
                    if let Some(sender) = connected.get(message.from) {
                        inbox.bsms.push(own_bsm(sender, t));
                    }
                }
                MessageKind::Cpm => {
                    if let Some(&Some(cpm)) = sent.get(message.from) {
                        match inbox.cpms.get_mut(cpms) {
                            Some(slot) => copy_cpm(cpm, slot),
                            None => inbox.cpms.push(cpm.clone()),
                        }
                        cpms += 1;
                    }
                }
            }
        }
        inbox.cpms.truncate(cpms);
    };
    (receivers.into_vec().into_par_iter())
        .zip(inboxes.into_vec())
        .for_each(fill);
}

/// `*to = from.clone()`, copying only the objects `from` carries.
fn copy_cpm(from: &Cpm, to: &mut Cpm) {
    let Cpm {
        station,
        tick,
        pose,
        speed,
        sensor_info,
        objects,
    } = from;
    (to.station, to.tick, to.pose) = (*station, *tick, *pose);
    (to.speed, to.sensor_info) = (*speed, *sensor_info);
    to.objects.clear();
    // Cannot fail: both lists have the same capacity.
    let _ = to.objects.extend_from_slice(objects);
}
