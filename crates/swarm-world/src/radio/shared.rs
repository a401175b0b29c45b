//! The plain way's store of broadcasts: each broadcast over a plain link class is one
//! entry for all its recipients — its key, its message and a bit per recipient that gets
//! a copy — instead of a copy in every recipient's queue; each recipient keeps a cursor
//! into the log. At 255 UGVs a tick's broadcasts are about 50 entries instead of 13 000
//! copies stored into 255 queues, each store a cache miss in a world whose data the
//! vehicle processes evicted since the last tick.
//!
//! The log holds its entries in key order (the caller appends only keys at or after the
//! last), so a recipient's due copies are the entries from its cursor on, up to the first
//! not yet due, that have its bit. An entry is dropped from the front once every
//! recipient with its bit has taken it; a recipient that will never take again (dead) is
//! forgotten ([`SharedLog::forget`]) so that it pins nothing.

use std::collections::VecDeque;

/// (delivery tick, arrival time's bits, sequence): the order of delivery, as the queues'.
pub(super) type Key = (u64, u64, u64);

struct Entry {
    key: Key,
    msg: u32,
    /// Recipients whose copy is still to be taken.
    pending: u32,
}

pub(super) struct SharedLog {
    entries: VecDeque<Entry>,
    /// `words` bits-words per entry, parallel to `entries`: bit r = recipient r's copy.
    masks: VecDeque<u64>,
    words: usize,
    /// The absolute index of `entries.front()` (entries dropped so far).
    base: u64,
    /// Per recipient: the absolute index of the first entry it has not looked at.
    cursor: Vec<u64>,
    /// The entry being appended: its mask is pushed, its entry not yet.
    open: bool,
}

impl SharedLog {
    pub(super) fn new(n_vehicles: usize) -> Self {
        Self {
            entries: VecDeque::new(),
            masks: VecDeque::new(),
            words: n_vehicles.div_ceil(64).max(1),
            base: 0,
            cursor: vec![0; n_vehicles],
            open: false,
        }
    }

    /// Whether an entry with `key` may be appended (keys stay in order).
    pub(super) fn accepts(&self, key: Key) -> bool {
        self.entries.back().is_none_or(|e| e.key <= key)
    }

    /// Starts an entry: its recipients are added with [`SharedLog::add`], then
    /// [`SharedLog::close`] appends it.
    pub(super) fn open(&mut self) {
        debug_assert!(!self.open);
        self.masks.extend(std::iter::repeat_n(0, self.words));
        self.open = true;
    }

    /// Recipient `r` gets a copy of the open entry (false: no such recipient).
    pub(super) fn add(&mut self, r: u16) -> bool {
        let r = r as usize;
        if r >= self.cursor.len() {
            return false;
        }
        let at = self.masks.len() - self.words + r / 64;
        self.masks[at] |= 1 << (r % 64);
        true
    }

    /// Appends the open entry (none added: it is dropped); returns how many recipients it
    /// has (each counted once, however often it was added).
    pub(super) fn close(&mut self, key: Key, msg: u32) -> u32 {
        debug_assert!(self.open);
        self.open = false;
        let from = self.masks.len() - self.words;
        let pending = self.masks.range(from..).map(|w| w.count_ones()).sum::<u32>();
        if pending == 0 {
            self.masks.truncate(from);
        } else {
            self.entries.push_back(Entry { key, msg, pending });
        }
        pending
    }

    fn has(&self, at: usize, r: usize) -> bool {
        self.masks[at * self.words + r / 64] & (1 << (r % 64)) != 0
    }

    /// Recipient `r`'s first copy due at `tick` (key, message), if any; passes over the
    /// entries before it that are not for `r`.
    pub(super) fn peek(&mut self, r: u16, tick: u64) -> Option<(Key, u32)> {
        let r = r as usize;
        let c = self.cursor.get(r).copied()?.max(self.base);
        let mut at = (c - self.base) as usize;
        let found = loop {
            let Some(e) = self.entries.get(at) else {
                break None;
            };
            if e.key.0 > tick {
                break None;
            }
            if self.has(at, r) {
                break Some((e.key, e.msg));
            }
            at += 1;
        };
        self.cursor[r] = self.base + at as u64;
        found
    }

    /// Takes the copy that [`SharedLog::peek`] just found for `r`.
    pub(super) fn pop(&mut self, r: u16) {
        let r = r as usize;
        let at = (self.cursor[r] - self.base) as usize;
        if let Some(e) = self.entries.get_mut(at) {
            e.pending = e.pending.saturating_sub(1);
            self.cursor[r] += 1;
        }
    }

    /// Takes every copy due for `r` at `tick`, in order, giving each (key, message) to
    /// `f`: [`SharedLog::peek`] and [`SharedLog::pop`] in a loop, in one pass.
    pub(super) fn take_all(&mut self, r: u16, tick: u64, mut f: impl FnMut(Key, u32)) {
        let ri = r as usize;
        let Some(c) = self.cursor.get(ri).copied() else {
            return;
        };
        let mut at = (c.max(self.base) - self.base) as usize;
        let (word, bit) = (ri / 64, 1u64 << (ri % 64));
        while let Some(e) = self.entries.get_mut(at) {
            if e.key.0 > tick {
                break;
            }
            if self.masks[at * self.words + word] & bit != 0 {
                e.pending = e.pending.saturating_sub(1);
                f(e.key, e.msg);
            }
            at += 1;
        }
        self.cursor[ri] = self.base + at as u64;
    }

    /// Drops the entries at the front that every recipient has taken.
    pub(super) fn trim(&mut self) {
        while self.entries.front().is_some_and(|e| e.pending == 0) {
            self.entries.pop_front();
            self.masks.drain(..self.words);
            self.base += 1;
        }
    }

    /// Recipient `r` will take nothing more: its copies not yet taken are dropped, each
    /// message given to `release`, and it gets no bit in later entries it does not get.
    pub(super) fn forget(&mut self, r: u16, mut release: impl FnMut(u32)) {
        let ri = r as usize;
        let Some(c) = self.cursor.get(ri).copied() else {
            return;
        };
        let from = (c.max(self.base) - self.base) as usize;
        for at in from..self.entries.len() {
            if self.has(at, ri) {
                self.masks[at * self.words + ri / 64] &= !(1 << (ri % 64));
                let e = &mut self.entries[at];
                e.pending = e.pending.saturating_sub(1);
                release(e.msg);
            }
        }
        self.cursor[ri] = self.base + self.entries.len() as u64;
        self.trim();
    }

    /// Entries stored now.
    #[cfg(test)]
    pub(super) fn len(&self) -> usize {
        self.entries.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn entry(log: &mut SharedLog, due: u64, msg: u32, to: &[u16]) {
        log.open();
        for &r in to {
            log.add(r);
        }
        let n = log.close((due, 0, msg as u64), msg);
        let mut distinct: Vec<u16> = to
            .iter()
            .copied()
            .filter(|&r| (r as usize) < log.cursor.len())
            .collect();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(n as usize, distinct.len(), "each recipient once, none beyond the table");
    }

    fn take(log: &mut SharedLog, r: u16, tick: u64) -> Vec<u32> {
        let mut got = Vec::new();
        while let Some((_, m)) = log.peek(r, tick) {
            got.push(m);
            log.pop(r);
        }
        log.trim();
        got
    }

    /// [`take`] in one pass.
    fn take_all(log: &mut SharedLog, r: u16, tick: u64) -> Vec<u32> {
        let mut got = Vec::new();
        log.take_all(r, tick, |_, m| got.push(m));
        log.trim();
        got
    }

    #[test]
    fn each_recipient_takes_its_own_copies_once_in_order_and_the_log_empties() {
        let mut log = SharedLog::new(130);
        entry(&mut log, 1, 10, &[1, 2, 129]);
        entry(&mut log, 1, 11, &[2, 2]);
        entry(&mut log, 2, 12, &[1, 129, 200]);
        entry(&mut log, 2, 13, &[]);
        assert_eq!(log.len(), 3, "an entry for nobody is not kept");
        assert_eq!(take(&mut log, 2, 0), Vec::<u32>::new(), "nothing due before its tick");
        assert_eq!(take(&mut log, 2, 5), vec![10, 11]);
        assert_eq!(take(&mut log, 2, 5), Vec::<u32>::new(), "taken once");
        assert_eq!(take_all(&mut log, 1, 1), vec![10]);
        assert_eq!(log.len(), 3, "10 still waits for 129");
        assert_eq!(take_all(&mut log, 129, 1), vec![10]);
        assert_eq!(log.len(), 1, "10 and 11 taken by all");
        assert_eq!(take(&mut log, 1, 2), vec![12]);
        assert_eq!(take_all(&mut log, 129, 2), vec![12]);
        assert_eq!(take_all(&mut log, 129, 2), Vec::<u32>::new(), "taken once");
        assert_eq!(log.len(), 0);
    }

    #[test]
    fn a_forgotten_recipient_pins_nothing_and_its_copies_are_released() {
        let mut log = SharedLog::new(8);
        entry(&mut log, 1, 1, &[3, 4]);
        entry(&mut log, 2, 2, &[3, 4]);
        entry(&mut log, 3, 3, &[4]);
        assert_eq!(take(&mut log, 4, 9), vec![1, 2, 3]);
        assert_eq!(log.len(), 3, "3 has not taken 1 and 2 (and 3 waits behind them)");
        let mut released = Vec::new();
        log.forget(3, |m| released.push(m));
        assert_eq!(released, vec![1, 2]);
        assert_eq!(log.len(), 0);
        assert_eq!(take(&mut log, 3, 9), Vec::<u32>::new());
    }
}
