"""The bus adapters, driven the way real MPU-6050 drivers drive a real bus.

Two drivers are written here as their authors write them:

* a CircuitPython one (the Adafruit_CircuitPython_MPU6050 pattern): ``I2CDevice`` with an
  address probe and the lock, register descriptors doing read-modify-write with
  ``writeto_then_readfrom`` on one buffer (``out_end=1, in_start=1``), and each axis read as
  its own 2-byte transfer;
* a Raspberry-Pi one (the ``mpu6050`` python package pattern): ``import smbus`` at module
  level, ``read_byte_data`` pairs per axis, plus 14-byte ``read_i2c_block_data`` bursts and
  ``read_word_data`` with the byte swap.

The only change from the real ones: they take the ``sleep`` function to call (a SimClock's,
which moves the device's time, in place of ``time.sleep``). Physical values are compared
with the truth of the same sample within 1 LSB (the ADC rounds to 0.5 LSB).
"""

import errno
import math
import struct
import sys
import time
import types

import numpy as np
import pytest

from sim_core.chip.bus import VirtualI2C, VirtualSMBus, i2c_msg
from sim_core.chip.chain import Mpu6050Chain
from sim_core.chip.mpu6050_device import Mpu6050Device, SimClock
from sim_core.chip.smbus import SMBus as ShimSMBus
from sim_core.chip.smbus import install_smbus_shim
from sim_core.motion import Motion, constant_rates_law
from sim_core.presets import load_preset
from sim_core.simulation import SampleBlock, SimulationConfig

DEG = math.pi / 180.0
G0 = 9.80665


def steady_config():
    """'ideal' preset, constant body rate and tilt: the DLPF passes the truth unchanged."""
    law = constant_rates_law(initial_euler_rad=(0.0, 0.3, -0.2), euler_rates_rad_s=(0.5, 0.0, 0.0))
    return SimulationConfig(duration_s=1.0, sampling=Mpu6050Chain(), imu=load_preset("ideal").imu_model(),
                            motion=Motion(attitude=law))


def device(address=0x68, seed=7, **kw):
    clock = SimClock()
    dev = Mpu6050Device.from_config(steady_config(), seed=seed, address=address, time_fn=clock.now, **kw)
    return dev, clock


def truth(dev: Mpu6050Device) -> SampleBlock:
    assert dev.last_sample is not None
    return dev.last_sample


# --- a CircuitPython driver (adafruit_bus_device / adafruit_register style) ---

class I2CDevice:
    """Like adafruit_bus_device.i2c_device.I2CDevice."""

    def __init__(self, i2c, device_address, probe=True):
        self.i2c = i2c
        self.device_address = device_address
        if probe:
            self._probe_for_device()

    def readinto(self, buf, *, start=0, end=None):
        self.i2c.readfrom_into(self.device_address, buf, start=start, end=end)

    def write(self, buf, *, start=0, end=None):
        self.i2c.writeto(self.device_address, buf, start=start, end=end)

    def write_then_readinto(self, out_buffer, in_buffer, *, out_start=0, out_end=None, in_start=0,
                            in_end=None):
        self.i2c.writeto_then_readfrom(self.device_address, out_buffer, in_buffer, out_start=out_start,
                                       out_end=out_end, in_start=in_start, in_end=in_end)

    def __enter__(self):
        while not self.i2c.try_lock():
            time.sleep(0)
        return self

    def __exit__(self, *exc):
        self.i2c.unlock()
        return False

    def _probe_for_device(self):
        while not self.i2c.try_lock():
            time.sleep(0)
        try:
            self.i2c.writeto(self.device_address, b"")
        except OSError:
            try:
                self.i2c.readfrom_into(self.device_address, bytearray(1))
            except OSError:
                raise ValueError(f"No I2C device at address: 0x{self.device_address:x}") from None
        finally:
            self.i2c.unlock()


class RWBits:
    """Like adafruit_register.i2c_bits.RWBits (one-byte register)."""

    def __init__(self, num_bits, register_address, lowest_bit):
        self.bit_mask = ((1 << num_bits) - 1) << lowest_bit
        self.lowest_bit = lowest_bit
        self.buffer = bytearray(2)
        self.buffer[0] = register_address

    def __get__(self, obj, objtype=None):
        with obj.i2c_device as i2c:
            i2c.write_then_readinto(self.buffer, self.buffer, out_end=1, in_start=1)
        return (self.buffer[1] & self.bit_mask) >> self.lowest_bit

    def __set__(self, obj, value):
        with obj.i2c_device as i2c:
            i2c.write_then_readinto(self.buffer, self.buffer, out_end=1, in_start=1)
            self.buffer[1] = (self.buffer[1] & ~self.bit_mask & 0xFF) | (value << self.lowest_bit)
            i2c.write(self.buffer)


class RWBit(RWBits):
    def __init__(self, register_address, bit):
        super().__init__(1, register_address, bit)

    def __get__(self, obj, objtype=None):
        return bool(super().__get__(obj, objtype))


class UnaryStruct:
    """Like adafruit_register.i2c_struct.UnaryStruct."""

    def __init__(self, register_address, struct_format):
        self.format = struct_format
        self.address = register_address

    def __get__(self, obj, objtype=None):
        buf = bytearray(1 + struct.calcsize(self.format))
        buf[0] = self.address
        with obj.i2c_device as i2c:
            i2c.write_then_readinto(buf, buf, out_end=1, in_start=1)
        return struct.unpack_from(self.format, memoryview(buf)[1:])[0]

    def __set__(self, obj, value):
        buf = bytearray(1 + struct.calcsize(self.format))
        buf[0] = self.address
        struct.pack_into(self.format, buf, 1, value)
        with obj.i2c_device as i2c:
            i2c.write(buf)


class ROUnaryStruct(UnaryStruct):
    def __set__(self, obj, value):
        raise AttributeError("read-only register")


class StructArray:
    """Like adafruit_register.i2c_struct_array.StructArray: one transfer per element."""

    def __init__(self, register_address, struct_format, count):
        self.format, self.address, self.count = struct_format, register_address, count

    def __get__(self, obj, objtype=None):
        size = struct.calcsize(self.format)
        out = []
        for i in range(self.count):
            buf = bytearray(1 + size)
            buf[0] = self.address + size * i
            with obj.i2c_device as i2c:
                i2c.write_then_readinto(buf, buf, out_end=1, in_start=1)
            out.append(struct.unpack_from(self.format, buf, 1))
        return out


class CircuitPythonMPU6050:
    """The Adafruit driver's sequence (with the reset poll and the 0b111 << 3 path reset)."""

    _device_id = ROUnaryStruct(0x75, ">B")
    _reset = RWBit(0x6B, 7)
    sleep = RWBit(0x6B, 6)
    _clock_source = RWBits(3, 0x6B, 0)
    _signal_path_reset = RWBits(3, 0x68, 3)
    sample_rate_divisor = UnaryStruct(0x19, ">B")
    _filter_bandwidth = RWBits(3, 0x1A, 0)
    _gyro_range = RWBits(2, 0x1B, 3)
    _accel_range = RWBits(2, 0x1C, 3)
    _raw_accel_data = StructArray(0x3B, ">h", 3)
    _raw_gyro_data = StructArray(0x43, ">h", 3)
    _raw_temp_data = ROUnaryStruct(0x41, ">h")
    _fifo_en = UnaryStruct(0x23, ">B")
    _user_ctrl = UnaryStruct(0x6A, ">B")
    _fifo_count = ROUnaryStruct(0x72, ">H")

    def __init__(self, i2c_bus, address=0x68, *, sleep=time.sleep):
        self._sleep = sleep
        self.i2c_device = I2CDevice(i2c_bus, address)
        if self._device_id != 0x68:
            raise RuntimeError("Failed to find MPU6050 - check your wiring!")
        self.reset_polls = self.reset()
        self.sample_rate_divisor = 0
        self._filter_bandwidth = 0
        self._gyro_range = 1  # +/-500 deg/s
        self._accel_range = 0  # +/-2 g
        sleep(0.100)
        self._clock_source = 1  # PLL with the X gyro
        sleep(0.100)
        self.sleep = False
        sleep(0.010)

    def reset(self):
        self._reset = True
        polls = 0
        while self._reset is True:
            polls += 1
            self._sleep(0.001)
        self._sleep(0.100)
        self._signal_path_reset = 0b111
        self._sleep(0.100)
        return polls

    @property
    def acceleration(self):
        scale = {0: 16384, 1: 8192, 2: 4096, 3: 2048}[self._accel_range]
        return tuple(raw[0] / scale * G0 for raw in self._raw_accel_data)

    @property
    def gyro(self):  # rad/s, like the current Adafruit driver
        scale = {0: 131, 1: 65.5, 2: 32.8, 3: 16.4}[self._gyro_range]
        return tuple(math.radians(raw[0] / scale) for raw in self._raw_gyro_data)

    @property
    def temperature(self):
        return self._raw_temp_data / 340.0 + 36.53

    def start_fifo(self, fifo_en=0x78):
        self._user_ctrl = 0x04  # FIFO_RESET
        self._fifo_en = fifo_en
        self._user_ctrl = 0x40  # FIFO_EN

    def read_fifo(self):
        n = self._fifo_count
        buf = bytearray(n)
        with self.i2c_device as i2c:
            i2c.write_then_readinto(bytes([0x74]), buf)
        return buf


def test_circuitpython_driver_end_to_end_over_virtual_i2c():
    dev, clock = device()
    i2c = VirtualI2C(dev)
    mpu = CircuitPythonMPU6050(i2c, sleep=clock.sleep)
    assert 95 <= mpu.reset_polls <= 105  # DEVICE_RESET read 1 for 0.1 s of device time
    assert dev.peek(0x6B) == b"\x01" and dev.sampling
    assert dev.peek(0x1B) == bytes([1 << 3]) and dev.peek(0x68) == b"\x00"
    clock.sleep(0.01)
    ax, ay, az = mpu.acceleration  # three 2-byte transfers, one sample (the clock did not move)
    s = truth(dev)
    np.testing.assert_allclose((ax, ay, az), s.f_true_m_s2[0], rtol=0, atol=G0 / 16384)
    np.testing.assert_allclose(mpu.gyro, s.omega_true_rad_s[0], rtol=0, atol=DEG / 65.5)
    assert abs(mpu.temperature - s.temp_degc[0]) <= 1 / 340
    assert np.linalg.norm(s.f_true_m_s2[0]) == pytest.approx(G0)  # gravity only: a real check

    mpu._accel_range = 3  # +/-16 g from the next sample on
    assert dev.peek(0x1C) == bytes([3 << 3])
    clock.sleep(1 / 8000)
    np.testing.assert_allclose(mpu.acceleration, truth(dev).f_true_m_s2[0], rtol=0, atol=G0 / 2048)


def test_circuitpython_driver_reads_the_fifo():
    dev, clock = device()
    i2c = VirtualI2C(dev)
    mpu = CircuitPythonMPU6050(i2c, sleep=clock.sleep)
    mpu.start_fifo(0x78)  # gyro X/Y/Z + accel: 12-byte frames
    clock.sleep(0.004)  # 32 samples at 8 kHz
    data = mpu.read_fifo()
    assert len(data) == 32 * 12
    frames = np.frombuffer(bytes(data), ">i2").reshape(-1, 6)
    s = truth(dev)
    np.testing.assert_allclose(frames[:, 0:3] / 16384 * G0, np.broadcast_to(s.f_true_m_s2[0], (32, 3)),
                               rtol=0, atol=G0 / 16384)
    np.testing.assert_allclose(frames[:, 3:6] / 65.5 * DEG, np.broadcast_to(s.omega_true_rad_s[0], (32, 3)),
                               rtol=0, atol=DEG / 65.5)


def test_scan_probe_ad0_and_absent_addresses():
    d68, _ = device(0x68, seed=1)
    d69, _ = device(0x69, seed=2)
    i2c = VirtualI2C(d68, d69)
    assert i2c.try_lock()
    assert not i2c.try_lock()  # not re-entrant, like CircuitPython
    assert i2c.scan() == [0x68, 0x69]
    i2c.writeto(0x69, b"")  # a probe: no error
    buf = bytearray(1)
    i2c.writeto_then_readfrom(0x69, b"\x75", buf)
    assert buf == b"\x68"  # WHO_AM_I does not follow AD0
    with pytest.raises(OSError) as e:
        i2c.writeto(0x50, b"")
    assert e.value.errno == errno.ENODEV
    with pytest.raises(OSError):
        i2c.readfrom_into(0x50, buf)
    i2c.unlock()
    with pytest.raises(RuntimeError, match="lock"):
        i2c.writeto(0x68, b"\x75")
    with pytest.raises(ValueError, match="No I2C device"):
        I2CDevice(i2c, 0x50)
    with VirtualI2C(d68) as bus:
        assert bus.try_lock()
    with pytest.raises(ValueError, match="deinitialized"):
        bus.try_lock()
    with pytest.raises(ValueError, match="taken"):
        VirtualI2C(d68, d68)


def test_buffers_windows_and_one_buffer_for_both_directions():
    dev, clock = device()
    i2c = VirtualI2C(dev)
    assert i2c.try_lock()
    i2c.writeto(0x68, memoryview(bytearray(b"\xff\x6b\x00\xff"))[1:3])  # PWR_MGMT_1 = 0
    assert dev.peek(0x6B) == b"\x00"
    i2c.writeto(0x68, bytearray(b"\xee\x19\x07\xee"), start=1, end=3)  # SMPLRT_DIV = 7
    assert dev.peek(0x19) == b"\x07"
    clock.sleep(0.01)
    big = bytearray(20)
    big[0] = 0x3B
    i2c.writeto_then_readfrom(0x68, big, memoryview(big), out_end=1, in_start=3, in_end=17)
    assert big[0] == 0x3B and big[1:3] == b"\x00\x00" and big[17:] == bytes(3)
    assert bytes(big[3:17]) == dev.peek(0x3B, 14)
    view = memoryview(bytearray(8))
    i2c.writeto(0x68, b"\x75")
    i2c.readfrom_into(0x68, view, start=2, end=3)  # read from the pointer left by the write
    assert view.tobytes() == b"\x00\x00\x68" + bytes(5)
    with pytest.raises(TypeError, match="writable"):
        i2c.readfrom_into(0x68, b"\x00\x00")
    with pytest.raises(ValueError, match="start/end"):
        i2c.writeto(0x68, b"\x75", start=0, end=5)


# --- a Raspberry-Pi driver (the `mpu6050` python package pattern), loaded after the shim ---

RPI_DRIVER = '''
import smbus

class mpu6050:
    GRAVITIY_MS2 = 9.80665
    ACCEL_SCALE_MODIFIER_2G = 16384.0
    ACCEL_SCALE_MODIFIER_8G = 4096.0
    GYRO_SCALE_MODIFIER_250DEG = 131.0
    GYRO_SCALE_MODIFIER_1000DEG = 32.8
    ACCEL_RANGE_8G = 0x10
    GYRO_RANGE_1000DEG = 0x10
    FILTER_BW_44 = 0x03
    PWR_MGMT_1 = 0x6B
    ACCEL_XOUT0 = 0x3B
    TEMP_OUT0 = 0x41
    GYRO_XOUT0 = 0x43
    ACCEL_CONFIG = 0x1C
    GYRO_CONFIG = 0x1B
    MPU_CONFIG = 0x1A

    def __init__(self, address, bus=1):
        self.address = address
        self.bus = smbus.SMBus(bus)
        self.bus.write_byte_data(self.address, self.PWR_MGMT_1, 0x00)

    def read_i2c_word(self, register):
        high = self.bus.read_byte_data(self.address, register)
        low = self.bus.read_byte_data(self.address, register + 1)
        value = (high << 8) + low
        if value >= 0x8000:
            return -((65535 - value) + 1)
        return value

    def get_temp(self):
        return (self.read_i2c_word(self.TEMP_OUT0) / 340.0) + 36.53

    def set_accel_range(self, accel_range):
        self.bus.write_byte_data(self.address, self.ACCEL_CONFIG, 0x00)
        self.bus.write_byte_data(self.address, self.ACCEL_CONFIG, accel_range)

    def set_gyro_range(self, gyro_range):
        self.bus.write_byte_data(self.address, self.GYRO_CONFIG, 0x00)
        self.bus.write_byte_data(self.address, self.GYRO_CONFIG, gyro_range)

    def set_filter_range(self, filter_range=FILTER_BW_44):
        ext_sync_set = self.bus.read_byte_data(self.address, self.MPU_CONFIG) & 0b00111000
        return self.bus.write_byte_data(self.address, self.MPU_CONFIG, ext_sync_set | filter_range)

    def read_accel_range(self):
        return self.bus.read_byte_data(self.address, self.ACCEL_CONFIG)

    def get_accel_data(self, g=False):
        x = self.read_i2c_word(self.ACCEL_XOUT0)
        y = self.read_i2c_word(self.ACCEL_XOUT0 + 2)
        z = self.read_i2c_word(self.ACCEL_XOUT0 + 4)
        scale = {0x00: 16384.0, 0x08: 8192.0, 0x10: 4096.0, 0x18: 2048.0}[self.read_accel_range()]
        x, y, z = x / scale, y / scale, z / scale
        if g:
            return {'x': x, 'y': y, 'z': z}
        return {'x': x * self.GRAVITIY_MS2, 'y': y * self.GRAVITIY_MS2, 'z': z * self.GRAVITIY_MS2}

    def get_gyro_data(self):
        x = self.read_i2c_word(self.GYRO_XOUT0)
        y = self.read_i2c_word(self.GYRO_XOUT0 + 2)
        z = self.read_i2c_word(self.GYRO_XOUT0 + 4)
        scale = {0x00: 131.0, 0x08: 65.5, 0x10: 32.8, 0x18: 16.4}[
            self.bus.read_byte_data(self.address, self.GYRO_CONFIG)]
        return {'x': x / scale, 'y': y / scale, 'z': z / scale}
'''


def load_rpi_driver():
    mod = types.ModuleType("mpu6050_under_test")
    exec(compile(RPI_DRIVER, "mpu6050_under_test.py", "exec"), mod.__dict__)
    return mod


def test_rpi_driver_through_the_smbus_shim():
    dev, clock = device(0x69)
    saved = {n: sys.modules.get(n) for n in ("smbus", "smbus2")}
    with install_smbus_shim(VirtualSMBus(1, devices=[dev])):
        driver = load_rpi_driver()  # does `import smbus`
        mpu = driver.mpu6050(0x69)
        assert dev.sampling
        mpu.set_accel_range(mpu.ACCEL_RANGE_8G)
        mpu.set_gyro_range(mpu.GYRO_RANGE_1000DEG)
        mpu.set_filter_range(mpu.FILTER_BW_44)
        assert dev.settings.dlpf_cfg == 3 and dev.settings.afs_sel == 2 and dev.settings.fs_sel == 2
        clock.sleep(0.05)
        acc, gyro, temp = mpu.get_accel_data(), mpu.get_gyro_data(), mpu.get_temp()
        s = truth(dev)
        np.testing.assert_allclose([acc["x"], acc["y"], acc["z"]], s.f_true_m_s2[0], rtol=0, atol=G0 / 4096)
        np.testing.assert_allclose(np.radians([gyro["x"], gyro["y"], gyro["z"]]), s.omega_true_rad_s[0],
                                   rtol=0, atol=DEG / 32.8)
        assert abs(temp - s.temp_degc[0]) <= 1 / 340
        import smbus2  # the other name works too

        assert isinstance(smbus2.SMBus(1), VirtualSMBus)
        assert ShimSMBus(1).read_byte_data(0x69, 0x75) == 0x68  # this module's SMBus, same wires
    assert {n: sys.modules.get(n) for n in ("smbus", "smbus2")} == saved  # restored
    with pytest.raises(RuntimeError, match="install_smbus_shim"):
        ShimSMBus(1)


def smbus_wake_and_configure(bus, addr, sleep):
    """The usual Linux sequence: probe, WHO_AM_I, reset + poll, wake on the PLL, configure."""
    bus.write_quick(addr)
    assert bus.read_byte_data(addr, 0x75) == 0x68
    bus.write_byte_data(addr, 0x6B, 0x80)
    while bus.read_byte_data(addr, 0x6B) & 0x80:
        sleep(0.005)
    bus.write_byte_data(addr, 0x6B, 0x01)  # CLKSEL = 1, awake
    bus.write_i2c_block_data(addr, 0x19, [4, 0x02, 0x00, 0x10])  # 200 Hz, DLPF 2, 250 dps, 8 g


def read_motion(bus, addr):
    """One 14-byte burst: accel (3,), temp, gyro (3,) counts."""
    raw = bytes(bus.read_i2c_block_data(addr, 0x3B, 14))
    w = struct.unpack(">7h", raw)
    return np.array(w[0:3]), w[3], np.array(w[4:7])


def test_smbus2_driver_bursts_words_and_fifo():
    dev, clock = device()
    bus = VirtualSMBus(1, devices=[dev])
    smbus_wake_and_configure(bus, 0x68, clock.sleep)
    assert dev.settings.output_rate_hz == 200
    # DATA_RDY poll, then a burst
    while not bus.read_byte_data(0x68, 0x3A) & 0x01:
        clock.sleep(0.001)
    a, t, g = read_motion(bus, 0x68)
    s = truth(dev)
    np.testing.assert_allclose(a / 4096 * G0, s.f_true_m_s2[0], rtol=0, atol=G0 / 4096)
    np.testing.assert_allclose(g / 131 * DEG, s.omega_true_rad_s[0], rtol=0, atol=DEG / 131)
    assert bus.read_byte_data(0x68, 0x3A) == 0  # cleared by the poll's read
    # read_word_data is little-endian on the wire: MPU drivers swap the bytes
    w = bus.read_word_data(0x68, 0x47)
    gz = struct.unpack(">h", struct.pack("<H", w))[0]
    assert gz == g[2] and w == ((g[2] & 0xFF) << 8 | (g[2] >> 8 & 0xFF))
    # FIFO: reset + enable (accel, temp, gyro), count, then bytes in <= 32-byte blocks
    bus.write_byte_data(0x68, 0x6A, 0x04)
    bus.write_byte_data(0x68, 0x23, 0xF8)
    bus.write_byte_data(0x68, 0x6A, 0x40)
    clock.sleep(0.1)  # 20 samples
    hi, lo = bus.read_i2c_block_data(0x68, 0x72, 2)
    count = hi << 8 | lo
    assert count == 20 * 14
    data = bytearray()
    while len(data) < count:
        data += bytes(bus.read_i2c_block_data(0x68, 0x74, min(32, count - len(data))))
    frames = np.frombuffer(bytes(data), ">i2").reshape(20, 7)
    np.testing.assert_allclose(frames[:, 0:3] / 4096 * G0, np.tile(s.f_true_m_s2[0], (20, 1)),
                               rtol=0, atol=G0 / 4096)
    np.testing.assert_allclose(frames[:, 3] / 340 + 36.53, s.temp_degc[0], rtol=0, atol=1 / 340)
    np.testing.assert_allclose(frames[:, 4:7] / 131 * DEG, np.tile(s.omega_true_rad_s[0], (20, 1)),
                               rtol=0, atol=DEG / 131)
    # the same through i2c_rdwr: one combined transaction, no 32-byte limit
    clock.sleep(0.05)
    cnt_w, cnt_r = i2c_msg.write(0x68, [0x72]), i2c_msg.read(0x68, 2)
    bus.i2c_rdwr(cnt_w, cnt_r)
    n = int.from_bytes(bytes(cnt_r), "big")
    assert n == 10 * 14
    out, got = i2c_msg.write(0x68, b"\x74"), i2c_msg.read(0x68, n)
    bus.i2c_rdwr(out, got)
    assert len(list(got)) == n and bytes(got)[:14] == bytes(data[:14])  # steady motion: same frames
    with pytest.raises(ValueError, match="32"):
        bus.read_i2c_block_data(0x68, 0x74, 33)


def test_smbus_errors_and_lifecycle():
    dev, _ = device()
    with VirtualSMBus(1, devices=[dev]) as bus:
        with pytest.raises(OSError) as e:
            bus.read_byte_data(0x69, 0x75)
        assert e.value.errno == errno.EREMOTEIO
        with pytest.raises(OSError):
            bus.write_quick(0x10)
        bus.write_byte(0x68, 0x75)  # pointer, then a plain read
        assert bus.read_byte(0x68) == 0x68
        bus.write_word_data(0x68, 0x19, 0x0203)  # low byte first: SMPLRT_DIV=3, CONFIG=2
        assert dev.peek(0x19, 2) == b"\x03\x02"
        bus.write_i2c_block_data(0x68, 0x1B, [0x08, 0x10])
        # the word read back comes from the registers after the two written (auto-increment)
        assert bus.process_call(0x68, 0x19, 0x0405) == 0x1008
        assert dev.peek(0x19, 2) == b"\x05\x04"
    with pytest.raises(OSError) as e:  # closed
        bus.read_byte_data(0x68, 0x75)
    assert e.value.errno == errno.EBADF
    unopened = VirtualSMBus(devices=[dev])
    with pytest.raises(OSError):
        unopened.read_byte(0x68)
    unopened.open(1)
    assert unopened.read_byte_data(0x68, 0x75) == 0x68


def test_both_adapters_share_one_device():
    dev, clock = device()
    i2c = VirtualI2C(dev)
    bus = VirtualSMBus(1, share_with=i2c)
    bus.write_byte_data(0x68, 0x6B, 0x00)  # wake over SMBus
    clock.sleep(0.001)
    assert i2c.try_lock()
    buf = bytearray(1)
    i2c.writeto_then_readfrom(0x68, b"\x3a", buf)  # DATA_RDY seen (and cleared) over I2C
    assert buf == b"\x01"
    assert bus.read_byte_data(0x68, 0x3A) == 0


def self_test(bus, addr, sleep):
    """The datasheet self-test: STR = output(ST on) - output(ST off) at +/-250 deg/s and
    +/-8 g; pass if (STR - FT) / FT is within +/-14 %, FT from the trim codes."""
    bus.write_byte_data(addr, 0x1B, 0x00)
    bus.write_byte_data(addr, 0x1C, 0x10)
    sleep(0.02)
    a_off, _, g_off = read_motion(bus, addr)
    bus.write_byte_data(addr, 0x1B, 0xE0)
    bus.write_byte_data(addr, 0x1C, 0xF0)
    sleep(0.02)
    a_on, _, g_on = read_motion(bus, addr)
    bus.write_byte_data(addr, 0x1B, 0x00)
    bus.write_byte_data(addr, 0x1C, 0x10)
    x, y, z, a = bus.read_i2c_block_data(addr, 0x0D, 4)
    g_code = [x & 0x1F, y & 0x1F, z & 0x1F]
    a_code = [(x >> 3) & 0x1C | (a >> 4) & 3, (y >> 3) & 0x1C | (a >> 2) & 3, (z >> 3) & 0x1C | a & 3]
    ft_g = [25 * 131 * 1.046 ** (c - 1) if c else 0.0 for c in g_code]
    ft_g[1] = -ft_g[1]
    ft_a = [4096 * 0.34 * (0.92 / 0.34) ** ((c - 1) / 30) if c else 0.0 for c in a_code]
    change_g = (g_on - g_off - np.array(ft_g)) / np.array(ft_g)
    change_a = (a_on - a_off - np.array(ft_a)) / np.array(ft_a)
    return change_g, change_a


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_self_test_passes_the_datasheet_check(seed):
    dev, clock = device(seed=seed)
    bus = VirtualSMBus(1, devices=[dev])
    smbus_wake_and_configure(bus, 0x68, clock.sleep)
    change_g, change_a = self_test(bus, 0x68, clock.sleep)
    # (a part whose ST bits did nothing would show -100 %)
    assert np.all(np.abs(change_g) < 0.14) and np.all(np.abs(change_a) < 0.14), (change_g, change_a)
    clock.sleep(0.01)  # ST off again: back to the truth
    a, _, g = read_motion(bus, 0x68)
    np.testing.assert_allclose(g / 131 * DEG, truth(dev).omega_true_rad_s[0], rtol=0, atol=DEG / 131)
