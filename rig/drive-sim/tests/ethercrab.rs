//! ethercrab, the EtherCAT main device of the servo bridge, brings the
//! simulated drive up to OP over the in-process link and moves it.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use ethercrab::{MainDevice, MainDeviceConfig, PduStorage, Timeouts};
use slosh_drive_sim::link::{Clock, InProcess};
use slosh_drive_sim::{DriveSim, Identity, Mechanics};

const PDU: usize = PduStorage::element_size(1100);

fn params() -> slosh_model::Params {
    slosh_model::Params::from_config(&slosh_model::params::ModelConfig::default()).unwrap()
}

#[test]
fn ethercrab_brings_the_drive_to_op_and_reads_its_identity() {
    let storage: &'static PduStorage<8, PDU> = Box::leak(Box::new(PduStorage::new()));
    let (tx, rx, pdu_loop) = storage.try_split().unwrap();
    let sim = Arc::new(Mutex::new(DriveSim::new(
        Identity::R88D_KN04H_ECT,
        Mechanics::default(),
        params(),
    )));
    let clock = Clock::start();
    let _link = InProcess::start(tx, rx, sim.clone(), clock);
    let md = MainDevice::new(
        pdu_loop,
        Timeouts {
            wait_loop_delay: Duration::from_millis(1),
            mailbox_response: Duration::from_millis(200),
            ..Default::default()
        },
        MainDeviceConfig::default(),
    );
    futures_lite::future::block_on(async {
        let group = md
            .init_single_group::<4, 128>(ethercrab::std::ethercat_now)
            .await
            .expect("init");
        assert_eq!(group.len(), 1);
        let sd = group.subdevice(&md, 0).unwrap();
        assert_eq!(sd.identity().vendor_id, 0x83);
        assert_eq!(sd.identity().product_id, 0x07);
        let rev: u32 = sd.sdo_read(0x1018, 3).await.unwrap();
        assert_eq!(rev, 0x0002_0001);
        sd.sdo_write(0x6060, 0, 9i8).await.unwrap();
        sd.sdo_write_array(0x1C12, [0x1702u16]).await.unwrap();
        sd.sdo_write_array(0x1C13, [0x1B04u16]).await.unwrap();
        let bad = sd.sdo_write(0x6060, 0, 3i8).await;
        assert!(bad.is_err(), "mode 3 is not supported: {bad:?}");
        let group = group.into_op(&md).await.expect("op");
        let sd = group.subdevice(&md, 0).unwrap();
        assert_eq!(sd.io_raw().outputs().len(), 19);
        assert_eq!(sd.io_raw().inputs().len(), 33);
        for k in 0..40 {
            group.tx_rx(&md).await.expect("tx_rx");
            let sd = group.subdevice(&md, 0).unwrap();
            let mut o = sd.outputs_raw_mut();
            let cw: u16 = match k {
                0..=4 => 0x06,
                5..=9 => 0x07,
                _ => 0x0F,
            };
            o[0..2].copy_from_slice(&cw.to_le_bytes());
            o[2] = 9;
            o[7..11].copy_from_slice(&1_000_000i32.to_le_bytes());
            drop(o);
            std::thread::sleep(Duration::from_millis(1));
        }
        let sd = group.subdevice(&md, 0).unwrap();
        let i = sd.inputs_raw();
        let status = u16::from_le_bytes([i[2], i[3]]);
        assert_eq!(status & 0x6F, 0x27, "operation enabled: {status:#06x}");
    });
    let s = sim.lock().unwrap();
    assert!(
        s.device.drive.state()[6] > 0.05,
        "moving: {:?}",
        s.device.drive.state()
    );
}
