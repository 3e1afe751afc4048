//! The channel's deliveries into the receivers' inboxes for the next tick.

use civs_firmware::messages::Cpm;
use rayon::prelude::*;

use crate::channel::MessageKind;
use crate::tick::{Aired, PerStation};
use crate::world::Agent;

use super::back::{Decided, Vehicle};
use super::obu::own_bsm;

/// Turn the tick's deliveries into next tick's inboxes: the bits each station received (for ψ)
/// and, for protocols that read them, the messages. `vehicles`, `connected` and `decided` are
/// the record's stations.
pub(super) fn deliver(
    vehicles: &mut PerStation<Vehicle<'_>>,
    connected: &PerStation<&Agent>,
    decided: &PerStation<Decided>,
    aired: Aired<'_>,
) {
    let record = aired.record;
    let t = record.tick;
    for (i, v) in vehicles.indexed_mut() {
        v.bsms.clear();
        v.received_bits = aired.received_bits(i);
    }
    let reads: PerStation<bool> = vehicles.map(|v| v.brain.reads_received_messages());
    if !reads.iter().any(|&r| r) {
        vehicles.iter_mut().for_each(|v| v.cpms.clear());
        return;
    }
    // Which messages each receiver gets, in message order (serial and cheap); then the
    // receivers copy theirs in parallel (a CPM is kilobytes, and hundreds arrive).
    let mut inboxes: PerStation<Vec<u32>> = vehicles.map(|_| Vec::new());
    for (k, (message, receptions)) in aired.messages().enumerate() {
        for delivery in receptions {
            let rx = delivery.station();
            if !delivery.delivered() || rx == message.from || reads.get(rx) != Some(&true) {
                continue;
            }
            if let Some(inbox) = inboxes.get_mut(rx) {
                inbox.push(k as u32);
            }
        }
    }
    let fill = |(receiver, inbox): (&mut Vehicle<'_>, Vec<u32>)| {
        // Last tick's CPMs are overwritten in place: a CPM's list has room for 64 objects
        // and carries a few, and a clone would copy all of the room.
        let mut cpms = 0;
        for k in inbox {
            let Some(message) = record.messages.get(k as usize) else {
                continue;
            };
            match message.kind {
                MessageKind::Bsm => {
                    if let Some(sender) = connected.get(message.from) {
                        receiver.bsms.push(own_bsm(sender, t));
                    }
                }
                MessageKind::Cpm => {
                    if let Some(cpm) = decided.get(message.from).and_then(|d| d.cpm.as_ref()) {
                        match receiver.cpms.get_mut(cpms) {
                            Some(slot) => copy_cpm(cpm, slot),
                            None => receiver.cpms.push(cpm.clone()),
                        }
                        cpms += 1;
                    }
                }
            }
        }
        receiver.cpms.truncate(cpms);
    };
    (vehicles.as_mut_slice().par_iter_mut())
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
