"""Link budget of an underwater acoustic channel: pure functions of range, frequency, sea state.

Every function is a closed-form textbook formula, with f in kHz, d in m, levels in dB:

- :func:`absorption_db_km`: Thorp's absorption coefficient alpha(f), dB/km (Thorp 1967, as given
  by Urick, *Principles of Underwater Sound*, 3rd ed. 1983, and Stojanovic 2007 eq. 3), with the
  low-frequency form below 0.4 kHz;
- :func:`transmission_loss_db`: TL = k 10 log10(d) + d alpha / 1000, spreading exponent k (1
  cylindrical, 1.5 practical, 2 spherical; Stojanovic 2007 eq. 1-2, with d in m re 1 m);
- :func:`noise_psd_db`: ambient noise power spectral density, dB re 1 uPa^2/Hz, the sum in power
  of turbulence, shipping (activity s in [0, 1]), wind (speed w, m/s) and thermal noise (Coates
  1990 as used by Stojanovic 2007 eq. 6-7; Urick ch. 7);
- :func:`snr_db`: SNR = SL - TL - (N + 10 log10 B), B the receiver band in Hz (the passive sonar
  equation for a signal of source level SL, dB re 1 uPa at 1 m, over a flat noise band);
- :func:`ebn0`: Eb/N0 = SNR B / R as a ratio (energy per bit over noise density);
- :func:`ber_bpsk`: coherent BPSK, AWGN 0.5 erfc(sqrt(Eb/N0)) or Rayleigh fading
  0.5 (1 - sqrt(g / (1 + g))) with g the mean Eb/N0 (Proakis, *Digital Communications*, 5.2.7
  and 13.3; the UnetStack handbook's ``BasicAcousticChannel`` / ``UrickAcousticModel`` use the
  same chain: Urick's propagation and noise, then a BPSK error rate per bit);
- :func:`per_from_ber`: packet error 1 - (1 - BER)^n for n independent bits;
- :func:`mackenzie_sound_speed`: Mackenzie (1981), "Nine-term equation for sound speed in the
  oceans", J. Acoust. Soc. Am. 70(3), c(T, S, D) in m/s.

:class:`LinkBudget` evaluates the chain for one range with the parameters of
:class:`comms.config.AcousticConfig` (or any object with the same attributes).

What the model leaves out (the README's study says what it means for the results): multipath
(the channel is one ray), Doppler (the vehicles' speed shifts and spreads the band), sound-speed
profiles (refraction and shadow zones: the speed is one number), and the receiver's own
self-noise and directivity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

THORP_LOW_FREQUENCY_KHZ = 0.4
"""Below this frequency Thorp's fit is replaced by its low-frequency form (Stojanovic 2007)."""


def absorption_db_km(f_khz: float) -> float:
    """Thorp's absorption coefficient alpha(f) in dB/km, f in kHz (> 0).

    f >= 0.4 kHz: 0.11 f^2/(1 + f^2) + 44 f^2/(4100 + f^2) + 2.75e-4 f^2 + 0.003;
    f < 0.4 kHz: 0.002 + 0.11 f^2/(1 + f^2) + 0.011 f^2.
    """
    f2 = f_khz * f_khz
    if f_khz < THORP_LOW_FREQUENCY_KHZ:
        return 0.002 + 0.11 * f2 / (1.0 + f2) + 0.011 * f2
    return 0.11 * f2 / (1.0 + f2) + 44.0 * f2 / (4100.0 + f2) + 2.75e-4 * f2 + 0.003


def transmission_loss_db(d_m: float, f_khz: float, spreading: float) -> float:
    """TL = k 10 log10(d) + d alpha(f) / 1000, dB re 1 m (d in m; d below 1 m counts as 1 m,
    the reference distance of the source level)."""
    d = max(d_m, 1.0)
    return spreading * 10.0 * math.log10(d) + d * absorption_db_km(f_khz) / 1000.0


def noise_components_db(f_khz: float, shipping: float, wind: float) -> dict[str, float]:
    """The four ambient-noise spectra, dB re 1 uPa^2/Hz (f in kHz, s in [0, 1], w in m/s)."""
    lf = math.log10(f_khz)
    return {
        "turbulence": 17.0 - 30.0 * lf,
        "shipping": 40.0 + 20.0 * (shipping - 0.5) + 26.0 * lf - 60.0 * math.log10(f_khz + 0.03),
        "wind": 50.0 + 7.5 * math.sqrt(wind) + 20.0 * lf - 40.0 * math.log10(f_khz + 0.4),
        "thermal": -15.0 + 20.0 * lf,
    }


def noise_psd_db(f_khz: float, shipping: float, wind: float) -> float:
    """Total ambient noise PSD N(f) = 10 log10(sum 10^(Ni/10)), dB re 1 uPa^2/Hz."""
    total = sum(10.0 ** (n / 10.0) for n in noise_components_db(f_khz, shipping, wind).values())
    return 10.0 * math.log10(total)


def snr_db(source_level_db: float, tl_db: float, noise_db_hz: float, bandwidth_hz: float) -> float:
    """SNR = SL - TL - (N + 10 log10 B), dB (B in Hz)."""
    return source_level_db - tl_db - (noise_db_hz + 10.0 * math.log10(bandwidth_hz))


def ebn0(snr_ratio: float, bandwidth_hz: float, bitrate: float) -> float:
    """Eb/N0 = snr B / R (ratios, not dB)."""
    return snr_ratio * bandwidth_hz / bitrate


def ber_bpsk(ebn0_ratio: float, fading: str = "none") -> float:
    """BPSK bit error rate at Eb/N0 (a ratio): AWGN 0.5 erfc(sqrt(g)); Rayleigh (g the mean)
    0.5 (1 - sqrt(g / (1 + g)))."""
    g = max(ebn0_ratio, 0.0)
    if fading == "rayleigh":
        return 0.5 * (1.0 - math.sqrt(g / (1.0 + g)))
    if fading != "none":
        raise ValueError(f"fading must be none or rayleigh, got {fading!r}")
    return 0.5 * math.erfc(math.sqrt(g))


def per_from_ber(ber: float, frame_bits: int) -> float:
    """Packet error rate 1 - (1 - BER)^n, computed without cancellation for a small BER."""
    if ber >= 1.0:
        return 1.0
    return -math.expm1(frame_bits * math.log1p(-ber))


def mackenzie_sound_speed(temperature: float, salinity: float, depth: float) -> float:
    """Sound speed in sea water, m/s (Mackenzie 1981): T in deg C (2..30), S in ppt (25..40),
    D in m (0..8000), the range the fit was made for (standard error 0.07 m/s)."""
    t, s, d = temperature, salinity - 35.0, depth
    return (1448.96 + 4.591 * t - 5.304e-2 * t * t + 2.374e-4 * t ** 3 + 1.340 * s
            + 1.630e-2 * d + 1.675e-7 * d * d - 1.025e-2 * t * s - 7.139e-13 * t * d ** 3)


class ChannelParameters(Protocol):
    """What :class:`LinkBudget` reads (comms.config.AcousticConfig has it)."""

    frequency_khz: float
    source_level_db: float
    bandwidth_khz: float
    bitrate: float
    frame_bits: int
    spreading: float
    shipping: float
    wind: float
    fading: str
    preamble: float
    sound_speed_m_s: float


@dataclass(frozen=True, slots=True)
class LinkBudget:
    """The chain evaluated at one range (the JSON line of ``python -m comms.acoustic``)."""

    range_m: float
    absorption_db_km: float
    tl_db: float
    noise_db_hz: float
    snr_db: float
    ebn0_db: float
    ber: float
    per: float
    delay_s: float
    airtime_s: float

    @classmethod
    def at(cls, p: ChannelParameters, range_m: float) -> LinkBudget:
        alpha = absorption_db_km(p.frequency_khz)
        tl = transmission_loss_db(range_m, p.frequency_khz, p.spreading)
        noise = noise_psd_db(p.frequency_khz, p.shipping, p.wind)
        band = p.bandwidth_khz * 1000.0
        snr = snr_db(p.source_level_db, tl, noise, band)
        g = ebn0(10.0 ** (snr / 10.0), band, p.bitrate)
        ber = ber_bpsk(g, p.fading)
        return cls(range_m=range_m, absorption_db_km=alpha, tl_db=tl, noise_db_hz=noise,
                   snr_db=snr, ebn0_db=10.0 * math.log10(g) if g > 0.0 else -math.inf,
                   ber=ber, per=per_from_ber(ber, p.frame_bits),
                   delay_s=range_m / p.sound_speed_m_s, airtime_s=airtime_s(p))


def airtime_s(p: ChannelParameters) -> float:
    """Time a frame occupies the channel: frame_bits / bitrate + preamble, s."""
    return p.frame_bits / p.bitrate + p.preamble


def packet_error_rate(p: ChannelParameters, range_m: float) -> float:
    return LinkBudget.at(p, range_m).per


def reach_m(p: ChannelParameters, per_limit: float = 1.0 - 1e-6, hi: float = 1e6) -> float:
    """The range beyond which PER exceeds per_limit (TL grows with range, so PER does too):
    the default ``max_range`` of the acoustic model (farther frames are neither received nor
    heard as interference). Bisection to 1 m; ``hi`` if the link closes even there."""
    if packet_error_rate(p, hi) <= per_limit:
        return hi
    lo = 1.0
    if packet_error_rate(p, lo) > per_limit:
        return lo
    while hi - lo > 1.0:
        mid = 0.5 * (lo + hi)
        if packet_error_rate(p, mid) > per_limit:
            hi = mid
        else:
            lo = mid
    return hi
