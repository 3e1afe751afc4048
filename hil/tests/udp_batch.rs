//! The shim's batched datagram I/O (`civs_hil::udp`): `send_batch` puts each datagram on the wire
//! as its own datagram, in order, and `RecvBatch` takes what waits in one call, with each
//! datagram's length and sender, cutting an oversized one one byte past the largest frame.

use std::io;
use std::net::UdpSocket;
use std::time::Duration;

use civs_firmware::config::MAX_FRAME;
use civs_hil::udp::{send_batch, RecvBatch, Wait};

fn pair() -> (UdpSocket, UdpSocket) {
    let a = UdpSocket::bind("127.0.0.1:0").unwrap();
    let b = UdpSocket::bind("127.0.0.1:0").unwrap();
    b.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    (a, b)
}

#[test]
fn three_datagrams_sent_in_one_batch_arrive_as_three_in_order_with_their_sender() {
    let (a, b) = pair();
    let datagrams: [&[u8]; 3] = [b"first", b"", b"the third one"];
    send_batch(&a, &datagrams, Some(b.local_addr().unwrap())).unwrap();
    let mut batch = RecvBatch::new(8);
    let mut got = Vec::new();
    // Loopback delivers all three before `send_batch` returns; a slow kernel may split them.
    while got.len() < 3 {
        let n = batch.recv(&b, 8, Wait::ForOne).unwrap();
        for i in 0..n {
            let (data, from) = batch.get(i).unwrap();
            assert_eq!(from, Some(a.local_addr().unwrap()));
            got.push(data.to_vec());
        }
    }
    assert_eq!(
        got,
        vec![b"first".to_vec(), Vec::new(), b"the third one".to_vec()]
    );
    assert!(batch.get(batch.len()).is_none());
}

#[test]
fn a_connected_socket_sends_a_batch_to_its_peer() {
    let (a, b) = pair();
    a.connect(b.local_addr().unwrap()).unwrap();
    send_batch(&a, &[b"x".as_slice(), b"yz".as_slice()], None).unwrap();
    let mut buf = [0u8; 8];
    assert_eq!(b.recv(&mut buf).unwrap(), 1);
    assert_eq!(&buf[..1], b"x");
    assert_eq!(b.recv(&mut buf).unwrap(), 2);
    assert_eq!(&buf[..2], b"yz");
}

#[test]
fn a_datagram_longer_than_a_frame_is_cut_one_byte_past_the_largest_frame() {
    let (a, b) = pair();
    let long = vec![7u8; MAX_FRAME + 40];
    a.send_to(&long, b.local_addr().unwrap()).unwrap();
    let mut batch = RecvBatch::new(1);
    assert_eq!(batch.recv(&b, 1, Wait::ForOne).unwrap(), 1);
    let (data, _) = batch.get(0).unwrap();
    assert_eq!(data.len(), MAX_FRAME + 1);
}

#[test]
fn a_receive_that_may_not_wait_on_an_empty_socket_would_block() {
    let (_a, b) = pair();
    let mut batch = RecvBatch::new(4);
    let e = batch.recv(&b, 4, Wait::No).unwrap_err();
    assert_eq!(e.kind(), io::ErrorKind::WouldBlock);
    assert!(batch.is_empty());
}

#[test]
fn a_batch_takes_no_more_than_asked_and_leaves_the_rest_waiting() {
    let (a, b) = pair();
    let to = b.local_addr().unwrap();
    send_batch(&a, &[b"1".as_slice(), b"2", b"3", b"4", b"5"], Some(to)).unwrap();
    let mut batch = RecvBatch::new(8);
    let mut seen = Vec::new();
    while seen.len() < 5 {
        let n = batch.recv(&b, 2, Wait::ForOne).unwrap();
        assert!((1..=2).contains(&n), "asked for at most 2, got {n}");
        for i in 0..n {
            seen.push(batch.get(i).unwrap().0.to_vec());
        }
    }
    assert_eq!(seen, [b"1", b"2", b"3", b"4", b"5"].map(|d| d.to_vec()));
}
