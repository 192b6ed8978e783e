//! Reset and step must not allocate: counted with a global allocator wrapper in this test binary.
//! (MuJoCo itself works inside mjData's preallocated arena; this counts every Rust-side allocation.)

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use fetch_env::{FetchEnv, GoalEnv, Task};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        System.realloc(ptr, layout, new_size)
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn reset_and_step_allocate_nothing() {
    let assets = common::assets();
    for task in Task::ALL {
        let mut env = FetchEnv::new(task, &assets).unwrap();
        if task == Task::PickAndPlace {
            // Half the resets then grasp the object first.
            env.set_grasped_starts(0.5).unwrap();
        }
        env.reset(Some(0));
        env.step([0.0; 4]);
        let before = ALLOCATIONS.load(Ordering::SeqCst);
        let mut checksum = 0.0;
        for ep in 0..3 {
            checksum += env.reset(Some(ep)).observation[0];
            checksum += env.reset_to(None, [1.3, 0.75, 0.5]).unwrap().observation[0];
            for t in 0..50 {
                let x = (t as f64 * 0.1).sin();
                checksum += env.step([x, -x, x, -x]).reward;
            }
        }
        let after = ALLOCATIONS.load(Ordering::SeqCst);
        assert_eq!(
            after - before,
            0,
            "{task}: {} allocations in reset/step",
            after - before
        );
        assert!(checksum.is_finite());
    }
}
