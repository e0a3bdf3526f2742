//! Which lines of `/proc/interrupts` belong to a network interface.

use crate::facts::NetIface;

/// One IRQ of a network interface.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NicIrq {
    /// IRQ number (`/proc/irq/N`).
    pub irq: u32,
    /// The interface it serves.
    pub iface: String,
    /// Its name in `/proc/interrupts` (`virtio2-input.0`, `eth0-TxRx-0`).
    pub name: String,
}

/// The IRQs of `ifaces` in the text of `/proc/interrupts`, in table order.
///
/// An IRQ belongs to an interface when one of its action names is the interface name or
/// carries it as a dash-separated part (`eth0`, `eth0-TxRx-0`, `i40e-enp1s0f0-TxRx-3`), when
/// it is a virtio-net queue of the interface's device (`virtio2-input.0`, `virtio2-output.0`,
/// `virtio2-virtqueues`), or when its number is in the device's `msi_irqs`. Interfaces
/// without a device (bridges, `veth`, `ifb`) have none. Per-CPU rows (`NMI`, `LOC`) and
/// malformed lines are skipped.
pub fn nic_irqs(interrupts: &str, ifaces: &[NetIface]) -> Vec<NicIrq> {
    let mut lines = interrupts.lines();
    let cpus = lines.next().map_or(0, |h| h.split_whitespace().count());
    let mut out = Vec::new();
    for line in lines {
        let mut tokens = line.split_whitespace();
        let Some(irq) = tokens
            .next()
            .and_then(|t| t.strip_suffix(':'))
            .and_then(|n| n.parse::<u32>().ok())
        else {
            continue;
        };
        // The per-CPU counts, then the chip, the hardware IRQ and the action names.
        let rest: Vec<&str> = tokens.skip(cpus).collect();
        let names: Vec<&str> = rest
            .iter()
            .flat_map(|t| t.split(','))
            .filter(|t| !t.is_empty())
            .collect();
        for iface in ifaces.iter().filter(|i| i.device.is_some()) {
            let named = names.iter().find(|n| belongs(n, iface));
            let by_msi = iface.msi_irqs.contains(&irq);
            if named.is_some() || by_msi {
                let name = named
                    .map(|n| (*n).to_owned())
                    .or_else(|| rest.last().map(|n| (*n).to_owned()))
                    .unwrap_or_default();
                out.push(NicIrq {
                    irq,
                    iface: iface.name.clone(),
                    name,
                });
                break;
            }
        }
    }
    out
}

/// Whether the action name `n` serves `iface`.
fn belongs(n: &str, iface: &NetIface) -> bool {
    let name = iface.name.as_str();
    if n == name
        || n.starts_with(&format!("{name}-"))
        || n.contains(&format!("-{name}-"))
        || n.ends_with(&format!("-{name}"))
    {
        return true;
    }
    match iface.device.as_deref() {
        Some(dev) if dev.starts_with("virtio") => {
            n.starts_with(&format!("{dev}-input"))
                || n.starts_with(&format!("{dev}-output"))
                || n == format!("{dev}-virtqueues")
        }
        _ => false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TABLE: &str = "           CPU0       CPU1
 26:          0          2  IO-APIC   4-edge      ttyS0
 37:          0          0 PCI-MSIX-0000:00:03.0   0-edge      virtio2-config
 38:          0       4763 PCI-MSIX-0000:00:03.0   1-edge      virtio2-input.0
 39:       3816          0 PCI-MSIX-0000:00:03.0   2-edge      virtio2-output.0
 41:       1683          0 PCI-MSIX-0000:00:04.0   1-edge      virtio3-rx
 50:          1          0 IR-PCI-MSI 524288-edge      eth1-TxRx-0
 51:          1          0 IR-PCI-MSI 524289-edge      eth10-TxRx-0
 60:          5          5 IR-PCI-MSI 1-edge      mlx5_comp0@pci:0000:05:00.0
NMI:          0          0   Non-maskable interrupts
";

    fn iface(name: &str, dev: Option<&str>, msi: &[u32]) -> NetIface {
        NetIface {
            name: name.into(),
            device: dev.map(Into::into),
            msi_irqs: msi.to_vec(),
        }
    }

    #[test]
    fn virtio_queues_and_names_and_msi() {
        let ifaces = [
            iface("eth0", Some("virtio2"), &[]),
            iface("eth1", Some("0000:02:00.0"), &[]),
            iface("enp5s0", Some("0000:05:00.0"), &[60]),
            iface("ifb0", None, &[]),
        ];
        let found: Vec<(u32, String)> = nic_irqs(TABLE, &ifaces)
            .into_iter()
            .map(|i| (i.irq, i.iface))
            .collect();
        assert_eq!(
            found,
            vec![
                (38, "eth0".into()),
                (39, "eth0".into()),
                (50, "eth1".into()),
                (60, "enp5s0".into())
            ]
        );
    }
}
