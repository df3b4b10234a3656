//! The simulation step must not allocate: counted with a global allocator.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use heatflex_house::{Dataset, HouseParams, NativePlant, Plant, PlantInput};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn plant_step_does_not_allocate() {
    let data = Dataset::embedded().unwrap();
    let mut plant =
        NativePlant::new(HouseParams::default(), Arc::clone(&data.weather), 0.0).unwrap();
    let input = PlantInput {
        hp_set_c: 45.0,
        pump_modulation: 0.7,
    };
    plant.step(input, 60.0).unwrap();
    let before = ALLOCATIONS.load(Ordering::SeqCst);
    for i in 0..10_000 {
        let m = plant
            .step(
                PlantInput {
                    pump_modulation: (i % 11) as f64 / 10.0,
                    ..input
                },
                60.0,
            )
            .unwrap();
        std::hint::black_box(m);
    }
    let after = ALLOCATIONS.load(Ordering::SeqCst);
    assert_eq!(after - before, 0, "allocations during 10,000 plant steps");
}
