//! A list with a capacity fixed at construction: pushing beyond it is refused (the caller counts
//! it), so the list never reallocates.

/// A `Vec` that never grows past the capacity it was made with.
#[derive(Debug, Clone)]
pub struct Bounded<T> {
    items: Vec<T>,
}

impl<T> Bounded<T> {
    pub fn with_capacity(capacity: usize) -> Self {
        Bounded { items: Vec::with_capacity(capacity) }
    }

    /// Appends `item` if there is room; gives it back otherwise.
    ///
    /// # Errors
    /// The list is full.
    pub fn push(&mut self, item: T) -> Result<(), T> {
        if self.items.len() < self.items.capacity() {
            self.items.push(item);
            Ok(())
        } else {
            Err(item)
        }
    }

    pub fn clear(&mut self) {
        self.items.clear();
    }

    pub fn swap_remove(&mut self, i: usize) -> T {
        self.items.swap_remove(i)
    }

    pub fn as_mut_slice(&mut self) -> &mut [T] {
        &mut self.items
    }
}

impl<T> std::ops::Deref for Bounded<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.items
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_list_refuses_and_keeps_its_capacity() {
        let mut b = Bounded::with_capacity(2);
        let cap = b.items.capacity();
        for i in 0..cap {
            assert!(b.push(i).is_ok());
        }
        assert_eq!(b.push(99), Err(99));
        assert_eq!(b.items.capacity(), cap, "never grew");
        assert_eq!(b.len(), cap);
        b.clear();
        assert!(b.is_empty() && b.push(1).is_ok());
    }
}
