//! Bit I/O, MSB-first, on u64 accumulators: the Golomb–Rice index stream and the M-bit value
//! section are both bit-packed.

/// Writes an MSB-first bit stream into a pre-sized byte slice.
///
/// Every `put` stores the whole accumulator as 8 bytes at the write position and advances by the
/// complete bytes (no branch on a fill level); the bytes past them are zero or get rewritten by
/// the next store. The last 8 bytes of the slice go bytewise.
pub(super) struct BitWriter<'a> {
    out: &'a mut [u8],
    /// Next byte to write.
    pos: usize,
    /// Pending bits, left-aligned, zero below them; `n < 8` between calls.
    acc: u64,
    n: u32,
}

impl<'a> BitWriter<'a> {
    /// Longest code one `put` takes.
    pub(super) const MAX_PUT: u32 = 56;

    pub(super) fn new(out: &'a mut [u8]) -> Self {
        Self {
            out,
            pos: 0,
            acc: 0,
            n: 0,
        }
    }

    /// Appends the `len` (≤ 56) low bits of `v`, most significant first.
    ///
    /// Panics if the stream outgrows the slice (the callers size it exactly beforehand).
    #[inline]
    pub(super) fn put(&mut self, v: u64, len: u32) {
        debug_assert!(len <= Self::MAX_PUT);
        if len == 0 {
            return;
        }
        let v = v & ((1u64 << len) - 1);
        // n + len ≤ 63, so the shift is in 1..=63.
        self.acc |= v << (64 - self.n - len);
        self.n += len;
        if let Some(dst) = self.out.get_mut(self.pos..self.pos + 8) {
            dst.copy_from_slice(&self.acc.to_be_bytes());
            let bytes = self.n >> 3; // ≤ 7
            self.pos += bytes as usize;
            self.acc <<= bytes * 8;
            self.n &= 7;
        } else {
            while self.n >= 8 {
                self.out[self.pos] = (self.acc >> 56) as u8;
                self.pos += 1;
                self.acc <<= 8;
                self.n -= 8;
            }
        }
    }

    /// Appends q one-bits and a zero bit.
    #[cfg(test)]
    pub(super) fn put_unary(&mut self, mut q: u64) {
        while q >= 32 {
            self.put(0xFFFF_FFFF, 32);
            q -= 32;
        }
        self.put(((1u64 << q) - 1) << 1, q as u32 + 1);
    }

    /// Flushes the last partial byte (padded with zero bits); returns the bytes written.
    pub(super) fn finish(self) -> usize {
        if self.n == 0 {
            return self.pos;
        }
        self.out[self.pos] = (self.acc >> 56) as u8;
        self.pos + 1
    }
}

/// Reads an MSB-first bit stream from a byte slice.
pub(super) struct BitReader<'a> {
    data: &'a [u8],
    /// Next byte not yet (fully) in `acc`.
    pos: usize,
    /// Valid bits, left-aligned; below them only zeros or the stream's own next bits.
    pub(super) acc: u64,
    /// Number of valid bits, ≤ 63.
    pub(super) n: u32,
}

impl<'a> BitReader<'a> {
    pub(super) fn new(data: &'a [u8]) -> Self {
        Self {
            data,
            pos: 0,
            acc: 0,
            n: 0,
        }
    }

    /// Tops `acc` up to ≥ 56 valid bits, or to the end of the data.
    #[inline]
    pub(super) fn refill(&mut self) {
        if let Some(w) = self.data.get(self.pos..self.pos + 8) {
            let mut b = [0u8; 8];
            b.copy_from_slice(w);
            self.acc |= u64::from_be_bytes(b) >> self.n;
            let take = (63 - self.n) >> 3;
            self.pos += take as usize;
            self.n += take << 3;
        } else {
            while self.n <= 55 && self.pos < self.data.len() {
                self.acc |= (self.data[self.pos] as u64) << (56 - self.n);
                self.pos += 1;
                self.n += 8;
            }
        }
    }

    /// Drops `len` ≤ `n` valid bits.
    #[inline]
    pub(super) fn consume(&mut self, len: u32) {
        debug_assert!(len <= self.n && len < 64);
        self.acc <<= len;
        self.n -= len;
    }

    /// The next `len` (≤ 32) bits, or None at the end of the data.
    #[inline]
    pub(super) fn get(&mut self, len: u32) -> Option<u64> {
        if len == 0 {
            return Some(0);
        }
        if self.n < len {
            self.refill();
            if self.n < len {
                return None;
            }
        }
        let v = self.acc >> (64 - len);
        self.consume(len);
        Some(v)
    }

    /// Bits read so far.
    pub(super) fn bits_consumed(&self) -> u64 {
        self.pos as u64 * 8 - self.n as u64
    }
}
