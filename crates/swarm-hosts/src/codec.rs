//! A run's samples between hosts: each is its header and slice as the bytes of the
//! `#[repr(C)]` wire types (`bytemuck::Pod`: no padding, every bit pattern valid), after
//! an 8-byte tag (kind, vehicle, slice length). One Zenoh message carries a batch of them,
//! in order. Decoding checks every length before it reads; what the bytes *mean* (finite,
//! in range, the right sender) is checked where iceoryx2 samples are checked today: by
//! the world ([`swarm_wire::decode_output`]) and by each vehicle.
//!
//! Byte order: the hosts' own; the agent refuses a run from a host of the other order
//! ([`crate::proto::StartRun::little_endian`]).

use bytemuck::Pod;
use swarm_wire::{FrameHeader, InHeader, OutHeader, WireRadio, WireRef};

/// The longest slice a message may carry (elements): more than any run's inbox, outbox or
/// frame (a frame holds each message due once: 2·N per tick, N ≤ 4096).
pub const MAX_SLICE: usize = 1 << 16;

const TAG_FRAME: u8 = 1;
const TAG_INPUT: u8 = 2;
const TAG_STOP: u8 = 3;
const TAG_REPLY: u8 = 4;

/// A message from the world's host to a vehicle's.
#[derive(Debug, Clone, PartialEq)]
pub enum Down {
    /// A tick's radio frame (every vehicle of the host reads it).
    Frame(FrameHeader, Vec<WireRadio>),
    /// Vehicle `v`'s input of a tick (references into the frame of the same tick).
    Input(u16, InHeader, Vec<WireRef>),
    /// Vehicle `v` must stop.
    Stop(u16),
}

/// A message from a vehicle's host to the world's: a reply (or hello) of one vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct Up(pub OutHeader, pub Vec<WireRadio>);

/// Why bytes from the network were refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CodecError {
    #[error("a message cut short at byte {0}")]
    Short(usize),
    #[error("unknown message tag {0} at byte {1}")]
    Tag(u8, usize),
    #[error("a slice of {0} elements, more than {MAX_SLICE}")]
    TooLong(usize),
}

fn put_tag(out: &mut Vec<u8>, tag: u8, v: u16, n: usize) {
    out.push(tag);
    out.push(0);
    out.extend_from_slice(&v.to_ne_bytes());
    out.extend_from_slice(&(n as u32).to_ne_bytes());
}

fn put<H: Pod, T: Pod>(out: &mut Vec<u8>, tag: u8, v: u16, h: &H, items: &[T]) {
    put_tag(out, tag, v, items.len());
    out.extend_from_slice(bytemuck::bytes_of(h));
    out.extend_from_slice(bytemuck::cast_slice(items));
}

/// Appends `m` to a batch.
pub fn encode_down(out: &mut Vec<u8>, m: &Down) {
    match m {
        Down::Frame(h, msgs) => encode_frame(out, h, msgs),
        Down::Input(v, h, refs) => encode_input(out, *v, h, refs),
        Down::Stop(v) => put_tag(out, TAG_STOP, *v, 0),
    }
}

/// Appends a frame (as the world published it) to a batch.
pub fn encode_frame(out: &mut Vec<u8>, h: &FrameHeader, msgs: &[WireRadio]) {
    put(out, TAG_FRAME, 0, h, msgs);
}

/// Appends vehicle `v`'s input (as the world published it) to a batch.
pub fn encode_input(out: &mut Vec<u8>, v: u16, h: &InHeader, refs: &[WireRef]) {
    put(out, TAG_INPUT, v, h, refs);
}

/// Appends a reply to a batch (its header and outbox as the vehicle sent them).
pub fn encode_up(out: &mut Vec<u8>, h: &OutHeader, outbox: &[WireRadio]) {
    put(out, TAG_REPLY, h.vehicle.min(u16::MAX as u32) as u16, h, outbox);
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], CodecError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or(CodecError::Short(self.at))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn tag(&mut self) -> Result<(u8, u16, usize), CodecError> {
        let t = self.take(8)?;
        let n = u32::from_ne_bytes([t[4], t[5], t[6], t[7]]) as usize;
        if n > MAX_SLICE {
            return Err(CodecError::TooLong(n));
        }
        Ok((t[0], u16::from_ne_bytes([t[2], t[3]]), n))
    }
    fn pod<H: Pod>(&mut self) -> Result<H, CodecError> {
        Ok(bytemuck::pod_read_unaligned(self.take(std::mem::size_of::<H>())?))
    }
    fn slice<T: Pod>(&mut self, n: usize) -> Result<Vec<T>, CodecError> {
        let size = std::mem::size_of::<T>();
        let bytes = self.take(n * size)?;
        Ok(bytes.chunks_exact(size).map(bytemuck::pod_read_unaligned).collect())
    }
}

/// Every message of a batch from the world's host, in order.
pub fn decode_down(b: &[u8]) -> Result<Vec<Down>, CodecError> {
    let mut r = Reader { b, at: 0 };
    let mut out = Vec::new();
    while r.at < b.len() {
        let at = r.at;
        let (tag, v, n) = r.tag()?;
        out.push(match tag {
            TAG_FRAME => {
                let h = r.pod()?;
                Down::Frame(h, r.slice(n)?)
            }
            TAG_INPUT => {
                let h = r.pod()?;
                Down::Input(v, h, r.slice(n)?)
            }
            TAG_STOP => Down::Stop(v),
            t => return Err(CodecError::Tag(t, at)),
        });
    }
    Ok(out)
}

/// Every reply of a batch from a vehicle's host, in order.
pub fn decode_up(b: &[u8]) -> Result<Vec<Up>, CodecError> {
    let mut r = Reader { b, at: 0 };
    let mut out = Vec::new();
    while r.at < b.len() {
        let at = r.at;
        let (tag, _, n) = r.tag()?;
        if tag != TAG_REPLY {
            return Err(CodecError::Tag(tag, at));
        }
        let h = r.pod()?;
        out.push(Up(h, r.slice(n)?));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn radio(k: u32) -> WireRadio {
        WireRadio {
            sender: k,
            kind: 2,
            sent_s: 1.5 + k as f64,
            delivered_s: f64::NAN,
            data: [1.0, -2.0, f64::INFINITY, 4.0],
            flag: 7,
            _pad: 0,
        }
    }

    #[test]
    fn a_batch_round_trips_bit_for_bit() {
        let frame = FrameHeader {
            tick: 42,
            sent_mono_ns: 9,
            n_messages: 2,
            _pad: 0,
        };
        let input = InHeader {
            tick: 42,
            t_s: 0.84,
            sent_mono_ns: 1,
            kind: 1,
            n_inbox: 1,
            state: [0.5; 12],
        };
        let refs = vec![WireRef {
            frame_index: 1,
            _pad: 0,
            delivered_s: 0.8,
        }];
        let msgs = [
            Down::Frame(frame, vec![radio(0), radio(1)]),
            Down::Input(3, input, refs),
            Down::Stop(4),
        ];
        let mut b = Vec::new();
        msgs.iter().for_each(|m| encode_down(&mut b, m));
        let back = decode_down(&b).unwrap();
        assert_eq!(back.len(), 3);
        assert_eq!(back[1], msgs[1]);
        assert_eq!(back[2], msgs[2]);
        // (NaN != NaN: compare the frame's bits)
        let (Down::Frame(h, m), Down::Frame(h0, m0)) = (&back[0], &msgs[0]) else {
            panic!()
        };
        assert_eq!(h, h0);
        assert_eq!(bytemuck::cast_slice::<_, u8>(m), bytemuck::cast_slice::<_, u8>(m0));

        let out = OutHeader {
            tick: 42,
            vehicle: 3,
            n_outbox: 1,
            ..Default::default()
        };
        let mut b = Vec::new();
        encode_up(&mut b, &out, &[radio(3)]);
        encode_up(&mut b, &out, &[]);
        let up = decode_up(&b).unwrap();
        assert_eq!(up.len(), 2);
        assert_eq!(up[0].0, out);
        assert_eq!(up[1].1, vec![]);
    }

    #[test]
    fn hostile_bytes_are_refused_never_read_past() {
        let mut b = Vec::new();
        encode_down(&mut b, &Down::Frame(FrameHeader::default(), vec![radio(0); 3]));
        for cut in 1..b.len() {
            assert!(
                matches!(decode_down(&b[..cut]), Err(CodecError::Short(_))),
                "cut at {cut}"
            );
        }
        let mut bad = b.clone();
        bad[0] = 9;
        assert_eq!(decode_down(&bad), Err(CodecError::Tag(9, 0)));
        let mut long = b.clone();
        long[4..8].copy_from_slice(&u32::MAX.to_ne_bytes());
        assert_eq!(decode_down(&long), Err(CodecError::TooLong(u32::MAX as usize)));
        // a reply batch holds replies only
        assert!(matches!(decode_up(&b), Err(CodecError::Tag(1, 0))));
        assert_eq!(decode_up(&[]), Ok(vec![]));
    }
}
