//! The ground's input addresses: `udpin:HOST:PORT`, `udpout:HOST:PORT` (the protocol crate's
//! [`UdpLink`]) and `serial:PATH[:BAUD]` ([`SerialLink`]), all opened as one `Box<dyn Link>` so the
//! service runs the same code over either.

use sagscope_protocol::link::{Link, LinkAddress, LinkAddressError, UdpLink};

use super::serial::SerialLink;

/// Baud rate of `serial:PATH` without one (SiK telemetry radios).
pub const DEFAULT_BAUD: u32 = 57_600;

/// A parsed ground input address.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum GroundAddress {
    Udp(LinkAddress),
    /// `serial:/dev/ttyUSB0:57600`.
    Serial {
        path: String,
        baud: u32,
    },
}

/// An address the ground cannot use.
#[derive(Debug, thiserror::Error)]
pub enum GroundAddressError {
    #[error("serial address `{0}` has no device path (expected serial:PATH[:BAUD])")]
    NoSerialPath(String),
    #[error("serial address `{address}`: baud rate `{baud}` is not a positive integer")]
    BadBaud { address: String, baud: String },
    #[error("{0} (or serial:PATH[:BAUD])")]
    Udp(#[from] LinkAddressError),
}

/// Opening the link failed.
#[derive(Debug, thiserror::Error)]
#[error("cannot open {address}: {source}")]
pub struct OpenLinkError {
    pub address: String,
    pub source: std::io::Error,
}

impl GroundAddress {
    /// Parses `udpin:…`, `udpout:…` or `serial:PATH[:BAUD]`. A last `:` part that is all digits is the
    /// baud rate; otherwise the whole rest is the path and the baud rate is [`DEFAULT_BAUD`].
    pub fn parse(text: &str) -> Result<Self, GroundAddressError> {
        let Some(rest) = text.strip_prefix("serial:") else {
            return Ok(Self::Udp(LinkAddress::parse(text)?));
        };
        let (path, baud) = match rest.rsplit_once(':') {
            Some((path, baud)) if !baud.is_empty() && baud.bytes().all(|b| b.is_ascii_digit()) => {
                let baud = baud.parse::<u32>().ok().filter(|&b| b > 0).ok_or_else(|| {
                    GroundAddressError::BadBaud {
                        address: text.to_owned(),
                        baud: baud.to_owned(),
                    }
                })?;
                (path, baud)
            }
            _ => (rest, DEFAULT_BAUD),
        };
        if path.is_empty() {
            return Err(GroundAddressError::NoSerialPath(text.to_owned()));
        }
        Ok(Self::Serial {
            path: path.to_owned(),
            baud,
        })
    }

    /// Opens the link.
    pub async fn open(&self) -> Result<Box<dyn Link>, OpenLinkError> {
        let fail = |source| OpenLinkError {
            address: self.to_string(),
            source,
        };
        Ok(match self {
            Self::Udp(address) => Box::new(UdpLink::open(address).await.map_err(fail)?),
            Self::Serial { path, baud } => Box::new(SerialLink::open(path, *baud).map_err(fail)?),
        })
    }
}

impl std::fmt::Display for GroundAddress {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Udp(LinkAddress::UdpIn(a)) => write!(f, "udpin:{a}"),
            Self::Udp(LinkAddress::UdpOut(a)) => write!(f, "udpout:{a}"),
            Self::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_serial_and_udp() {
        assert_eq!(
            GroundAddress::parse("serial:/dev/ttyUSB0:57600").unwrap(),
            GroundAddress::Serial {
                path: "/dev/ttyUSB0".into(),
                baud: 57_600
            }
        );
        assert_eq!(
            GroundAddress::parse("serial:/dev/ttyACM1").unwrap(),
            GroundAddress::Serial {
                path: "/dev/ttyACM1".into(),
                baud: DEFAULT_BAUD
            }
        );
        assert_eq!(
            GroundAddress::parse("serial:/dev/ttyS0:921600")
                .unwrap()
                .to_string(),
            "serial:/dev/ttyS0:921600"
        );
        assert!(matches!(
            GroundAddress::parse("udpin:127.0.0.1:14550").unwrap(),
            GroundAddress::Udp(LinkAddress::UdpIn(_))
        ));
    }

    #[test]
    fn rejects_bad_addresses() {
        assert!(matches!(
            GroundAddress::parse("serial:"),
            Err(GroundAddressError::NoSerialPath(_))
        ));
        assert!(matches!(
            GroundAddress::parse("serial::57600"),
            Err(GroundAddressError::NoSerialPath(_))
        ));
        assert!(matches!(
            GroundAddress::parse("serial:/dev/ttyUSB0:0"),
            Err(GroundAddressError::BadBaud { .. })
        ));
        assert!(matches!(
            GroundAddress::parse("serial:/dev/ttyUSB0:99999999999"),
            Err(GroundAddressError::BadBaud { .. })
        ));
        assert!(matches!(
            GroundAddress::parse("tcp:1.2.3.4:5"),
            Err(GroundAddressError::Udp(_))
        ));
    }

    #[tokio::test]
    async fn missing_device_is_an_open_error() {
        let address = GroundAddress::parse("serial:/dev/sagscope-no-such-tty:57600").unwrap();
        let err = address.open().await.err().expect("no such device");
        assert!(err.to_string().contains("sagscope-no-such-tty"), "{err}");
    }
}
