"""The protocol facts of dbc/protocol.py agree with the contract and the DBC."""
from dbc import contract, protocol
from dbc.codec import Codec


def test_cycle_and_frame_lists_match_the_contract():
    assert contract.MESSAGES[protocol.SYNC_MESSAGE][2] == protocol.CYCLE_MS
    for name in protocol.TCU_FRAMES + protocol.SENSOR_MESSAGES:
        assert name in contract.MESSAGES
    for name in protocol.TCU_FRAMES:
        assert protocol.SYNC_ECHO_SIGNAL in contract.MESSAGES[name][4]
    assert not set(protocol.TCU_FRAMES) & set(protocol.PLANT_MESSAGES)
    assert set(protocol.TCU_FRAMES) | set(protocol.PLANT_MESSAGES) == set(contract.MESSAGES)


def test_strategy_names_are_the_dbc_value_table():
    db = Codec().db
    table = {int(k): str(v) for k, v in db.get_message_by_name("TCU_Status")
             .get_signal_by_name("Strategy").choices.items()}
    assert sorted(table) == sorted(int(v) for v in protocol.STRATEGY_BY_NAME.values())
    assert protocol.NAME_BY_STRATEGY[int(protocol.STRATEGY_BY_NAME["amt"])] == "amt"


def test_bitrate_is_the_dbc_baudrate():
    """The bit rate adapters and the hub are opened at is the DBC's Baudrate attribute."""
    from canbus.bus import DEFAULT_BITRATE
    db = Codec().db
    assert int(db.dbc.attributes["Baudrate"].value) == protocol.BITRATE == DEFAULT_BITRATE
