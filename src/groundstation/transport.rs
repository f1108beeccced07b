//! Where MAVLink bytes go, from one address string in the `mavlink` crate's syntax:
//! `udpout:HOST:PORT` (send to a listening GCS; replies come back to our port),
//! `udpin:ADDR:PORT` (listen; answer whoever spoke last), `serial:PATH:BAUD` (a radio).

use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::UdpSocket;
use tokio_serial::{SerialPortBuilderExt, SerialStream};

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    UdpOut(String),
    UdpIn(String),
    Serial { path: String, baud: u32 },
}

impl std::str::FromStr for Address {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let hint = "expected udpout:HOST:PORT, udpin:ADDR:PORT or serial:PATH:BAUD";
        let (kind, rest) = s.split_once(':').ok_or_else(|| format!("'{s}': {hint}"))?;
        let host_port = |rest: &str| -> Result<String, String> {
            let (host, port) = rest.rsplit_once(':').ok_or_else(|| format!("'{s}': missing port"))?;
            port.parse::<u16>().map_err(|_| format!("'{s}': port '{port}' is not a number 0–65535"))?;
            if host.is_empty() {
                return Err(format!("'{s}': missing host"));
            }
            Ok(rest.to_string())
        };
        match kind {
            "udpout" => Ok(Address::UdpOut(host_port(rest)?)),
            "udpin" => Ok(Address::UdpIn(host_port(rest)?)),
            "serial" => {
                let (path, baud) = rest.rsplit_once(':').ok_or_else(|| format!("'{s}': missing baud rate"))?;
                let baud = baud.parse().map_err(|_| format!("'{s}': baud rate '{baud}' is not a number"))?;
                if path.is_empty() {
                    return Err(format!("'{s}': missing device path"));
                }
                Ok(Address::Serial { path: path.to_string(), baud })
            }
            _ => Err(format!("'{s}': unknown transport '{kind}'; {hint}")),
        }
    }
}

/// What a receive produced.
pub enum Received {
    /// A whole datagram (frames never span datagrams).
    Datagram(usize),
    /// Part of a byte stream.
    Stream(usize),
}

pub enum Transport {
    Udp { socket: UdpSocket, peer: Option<SocketAddr>, fixed_peer: bool },
    Serial { port: Box<SerialStream>, path: String },
}

async fn resolve(host_port: &str) -> std::io::Result<SocketAddr> {
    tokio::net::lookup_host(host_port)
        .await?
        .next()
        .ok_or_else(|| std::io::Error::new(std::io::ErrorKind::NotFound, format!("{host_port} does not resolve")))
}

impl Transport {
    pub async fn open(address: &Address) -> std::io::Result<Transport> {
        match address {
            Address::UdpOut(target) => {
                let peer = resolve(target).await?;
                let any: SocketAddr = if peer.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }.parse().expect("literal");
                let socket = UdpSocket::bind(any).await?;
                Ok(Transport::Udp { socket, peer: Some(peer), fixed_peer: true })
            }
            Address::UdpIn(local) => {
                let socket = UdpSocket::bind(resolve(local).await?).await?;
                Ok(Transport::Udp { socket, peer: None, fixed_peer: false })
            }
            Address::Serial { path, baud } => {
                let port = tokio_serial::new(path, *baud).timeout(Duration::from_millis(100)).open_native_async()?;
                Ok(Transport::Serial { port: Box::new(port), path: path.clone() })
            }
        }
    }

    pub fn local_addr(&self) -> Option<SocketAddr> {
        match self {
            Transport::Udp { socket, .. } => socket.local_addr().ok(),
            Transport::Serial { .. } => None,
        }
    }

    /// Where sends go (UDP): the fixed target, or whoever spoke last.
    pub fn peer_addr(&self) -> Option<SocketAddr> {
        match self {
            Transport::Udp { peer, .. } => *peer,
            Transport::Serial { .. } => None,
        }
    }

    /// Waits for bytes. Cancel-safe: nothing is lost if the future is dropped.
    pub async fn recv(&mut self, buf: &mut [u8]) -> std::io::Result<Received> {
        match self {
            Transport::Udp { socket, peer, fixed_peer } => {
                let (n, from) = socket.recv_from(buf).await?;
                if !*fixed_peer {
                    *peer = Some(from);
                }
                Ok(Received::Datagram(n))
            }
            Transport::Serial { port, path } => match port.read(buf).await? {
                0 => Err(std::io::Error::new(std::io::ErrorKind::UnexpectedEof, format!("{path} closed"))),
                n => Ok(Received::Stream(n)),
            },
        }
    }

    /// Sends one frame; without a peer yet (`udpin` before anyone spoke) it is dropped.
    pub async fn send(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        match self {
            Transport::Udp { socket, peer: Some(peer), .. } => socket.send_to(bytes, *peer).await.map(|_| ()),
            Transport::Udp { peer: None, .. } => Ok(()),
            Transport::Serial { port, .. } => port.write_all(bytes).await,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_three_address_forms_and_explains_bad_ones() {
        assert_eq!("udpout:127.0.0.1:14550".parse(), Ok(Address::UdpOut("127.0.0.1:14550".into())));
        assert_eq!("udpin:0.0.0.0:14551".parse(), Ok(Address::UdpIn("0.0.0.0:14551".into())));
        assert_eq!(
            "serial:/dev/ttyUSB0:57600".parse(),
            Ok(Address::Serial { path: "/dev/ttyUSB0".into(), baud: 57600 })
        );
        for bad in ["", "udpout", "udpout:host", "udpout:host:99999", "tcp:1.2.3.4:5", "serial:/dev/tty:fast"] {
            assert!(bad.parse::<Address>().is_err(), "{bad}");
        }
    }
}
