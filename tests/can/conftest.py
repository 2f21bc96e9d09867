"""tests/can: the CAN contract. Registers the ``vm`` marker (also registered by
tests/vm) so that ``pytest tests/can`` alone knows it."""


def pytest_configure(config):
    config.addinivalue_line(
        "markers", "vm: boots the QEMU micro-VM with real SocketCAN vcan0 (slow)")
