//! A fixed-capacity ring buffer, allocated once: the EKF's history lives in two of these, so a
//! tick (the lockstep runs the estimator every one) allocates nothing.

/// Oldest first; pushing onto a full ring drops the oldest.
#[derive(Debug, Clone)]
pub struct Ring<T> {
    buf: Vec<T>,
    head: usize,
    cap: usize,
}

impl<T: Copy> Ring<T> {
    /// A ring of `capacity` (at least 1) entries, allocated now.
    pub fn with_capacity(capacity: usize) -> Self {
        let cap = capacity.max(1);
        Self { buf: Vec::with_capacity(cap), head: 0, cap }
    }

    pub fn len(&self) -> usize {
        self.buf.len()
    }

    pub fn is_empty(&self) -> bool {
        self.buf.is_empty()
    }

    pub fn is_full(&self) -> bool {
        self.buf.len() == self.cap
    }

    fn slot(&self, i: usize) -> usize {
        (self.head + i) % self.cap
    }

    /// The `i`-th oldest.
    pub fn get(&self, i: usize) -> Option<&T> {
        (i < self.len()).then(|| &self.buf[self.slot(i)])
    }

    pub fn get_mut(&mut self, i: usize) -> Option<&mut T> {
        let s = self.slot(i);
        (i < self.len()).then(|| &mut self.buf[s])
    }

    pub fn first(&self) -> Option<&T> {
        self.get(0)
    }

    pub fn last(&self) -> Option<&T> {
        self.len().checked_sub(1).and_then(|i| self.get(i))
    }

    /// Appends `value`; returns the oldest entry if it had to go to make room.
    pub fn push(&mut self, value: T) -> Option<T> {
        if self.buf.len() < self.cap {
            self.buf.push(value);
            None
        } else {
            let old = std::mem::replace(&mut self.buf[self.head], value);
            self.head = (self.head + 1) % self.cap;
            Some(old)
        }
    }

    /// Removes and returns the oldest.
    pub fn pop_front(&mut self) -> Option<T> {
        let first = *self.first()?;
        if self.buf.len() < self.cap {
            // Not wrapped yet: shift down (short rings; the wrapped case below is O(1)).
            self.buf.remove(0);
        } else {
            // Full: the slot becomes the newest's, so rotate the buffer to start at `head`.
            self.buf.rotate_left(self.head);
            self.head = 0;
            self.buf.remove(0);
        }
        Some(first)
    }

    /// Swaps the `i`-th and `j`-th oldest.
    pub fn swap(&mut self, i: usize, j: usize) {
        let (a, b) = (self.slot(i), self.slot(j));
        self.buf.swap(a, b);
    }

    /// Drops every entry (the allocation stays).
    pub fn clear(&mut self) {
        self.buf.clear();
        self.head = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn oldest_first_and_full_drops_the_oldest() {
        let mut r = Ring::with_capacity(3);
        assert!(r.is_empty() && r.last().is_none());
        assert_eq!((r.push(1), r.push(2), r.push(3)), (None, None, None));
        assert!(r.is_full());
        assert_eq!(r.push(4), Some(1));
        assert_eq!((r.first(), r.last(), r.get(1), r.get(3)), (Some(&2), Some(&4), Some(&3), None));
        r.swap(0, 2);
        *r.get_mut(1).unwrap() = 9;
        assert_eq!((r.get(0), r.get(1), r.get(2)), (Some(&4), Some(&9), Some(&2)));
        assert_eq!((r.pop_front(), r.len(), r.first()), (Some(4), 2, Some(&9)));
        assert_eq!(r.push(6), None);
        assert_eq!(
            (r.pop_front(), r.pop_front(), r.pop_front(), r.pop_front()),
            (Some(9), Some(2), Some(6), None)
        );
        r.clear();
        assert_eq!((r.len(), r.push(5), r.first()), (0, None, Some(&5)));
    }
}
