//! RTDE bytes from a controller (or anything that reaches the socket): the framer splits the
//! stream into packages, every package decodes as a reply or a data package, or is an error;
//! nothing panics, nothing reads past its package.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rtde::RobotStateSample;
use rtde::client::ClientCodec;
use rtde::messages::Reply;
use rtde::wire::{Framer, PackageType};

fuzz_target!(|data: &[u8]| {
    let codec = ClientCodec::new(1, 2);
    let mut state = RobotStateSample::default();
    let mut framer = Framer::new();
    // Fed in two pieces, as a socket may deliver it.
    let cut = data.first().map_or(0, |b| *b as usize).min(data.len());
    for piece in [&data[..cut], &data[cut..]] {
        let mut rest = piece;
        while !rest.is_empty() {
            let taken = framer.push(rest);
            rest = &rest[taken..];
            loop {
                match framer.next_package() {
                    Ok(Some(p)) => {
                        if p.ty == PackageType::DataPackage {
                            let _ = codec.decode_data_package(p.payload, &mut state);
                        } else {
                            let _ = Reply::decode(p.ty, p.payload);
                        }
                    }
                    Ok(None) => break,
                    Err(_) => {
                        framer = Framer::new();
                        break;
                    }
                }
            }
            if taken == 0 {
                break;
            }
        }
    }
});
