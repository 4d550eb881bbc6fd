# The frames and data IDs below are from commaai/opendbc (MIT licence):
#
# Copyright (c) 2020, Comma.ai, Inc.
#
# Permission is hereby granted, free of charge, to any person obtaining a copy of this software and associated
# documentation files (the "Software"), to deal in the Software without restriction, including without limitation
# the rights to use, copy, modify, merge, publish, distribute, sublicense, and/or sell copies of the Software, and
# to permit persons to whom the Software is furnished to do so, subject to the following conditions:
#
# The above copyright notice and this permission notice shall be included in all copies or substantial portions
# of the Software.
#
# THE SOFTWARE IS PROVIDED "AS IS", WITHOUT WARRANTY OF ANY KIND, EXPRESS OR IMPLIED, INCLUDING BUT NOT LIMITED TO
# THE WARRANTIES OF MERCHANTABILITY, FITNESS FOR A PARTICULAR PURPOSE AND NONINFRINGEMENT. IN NO EVENT SHALL THE
# AUTHORS OR COPYRIGHT HOLDERS BE LIABLE FOR ANY CLAIM, DAMAGES OR OTHER LIABILITY, WHETHER IN AN ACTION OF
# CONTRACT, TORT OR OTHERWISE, ARISING FROM, OUT OF OR IN CONNECTION WITH THE SOFTWARE OR THE USE OR OTHER DEALINGS
# IN THE SOFTWARE.

"""Real VW MQB frames recorded on cars, one per counter value, with their AUTOSAR E2E profile 2 checksums.

Copied from commaai/opendbc, opendbc/can/tests/test_checksums.py (test_vw_mqb_crc_LWI_01, _ESP_21, _ESP_05;
commit 06d8f46710612c10600fbda2583ef0e963539b53); the data IDs from opendbc/car/volkswagen/mqbcan.py.
"""

# message -> data ID (one byte, or one per counter value)
MQB_DATA_IDS: dict[str, int | list[int]] = {
    "LWI_01": 0x86,
    "ESP_21": [0xB4, 0xEF, 0xF8, 0x49, 0x1E, 0xE5, 0xC2, 0xC0, 0x97, 0x19, 0x3C, 0xC9, 0xF1, 0x98, 0xD6, 0x61],
    "ESP_05": 0x07,
}

MQB_FRAMES: dict[str, list[bytes]] = {
    "LWI_01": [
        b'\x6b\x00\xbd\x00\x00\x00\x00\x00',
        b'\xee\x01\x0a\x00\x00\x00\x00\x00',
        b'\xd8\x02\xa9\x00\x00\x00\x00\x00',
        b'\x03\x03\xbe\xa2\x12\x00\x00\x00',
        b'\x7b\x04\x31\x20\x03\x00\x00\x00',
        b'\x8b\x05\xe2\x85\x09\x00\x00\x00',
        b'\x63\x06\x13\x21\x00\x00\x00\x00',
        b'\x66\x07\x05\x00\x00\x00\x00\x00',
        b'\x49\x08\x0d\x00\x00\x00\x00\x00',
        b'\x5f\x09\x7e\x60\x01\x00\x00\x00',
        b'\xaf\x0a\x72\x20\x00\x00\x00\x00',
        b'\x59\x0b\x1b\x00\x00\x00\x00\x00',
        b'\xa8\x0c\x06\x00\x00\x00\x00\x00',
        b'\xbc\x0d\x72\x20\x00\x00\x00\x00',
        b'\xf9\x0e\x0f\x00\x00\x00\x00\x00',
        b'\x60\x0f\x62\xc0\x00\x00\x00\x00',
    ],
    "ESP_21": [
        b'\x66\xd0\x1f\x80\x45\x05\x00\x00',
        b'\x87\xd1\x1f\x80\x52\x05\x00\x00',
        b'\xcd\xd2\x1f\x80\x50\x06\x00\x00',
        b'\xfd\xd3\x1f\x80\x35\x02\x00\x00',
        b'\xfa\xd4\x1f\x80\x22\x05\x00\x00',
        b'\xfd\xd5\x1f\x80\x84\x04\x00\x00',
        b'\x2e\xd6\x1f\x80\xf0\x03\x00\x00',
        b'\x9f\xd7\x1f\x80\x00\x00\x00\x00',
        b'\x1e\xd8\x1f\x80\xb3\x03\x00\x00',
        b'\x61\xd9\x1f\x80\x6d\x05\x00\x00',
        b'\x44\xda\x1f\x80\x47\x02\x00\x00',
        b'\x86\xdb\x1f\x80\x3a\x02\x00\x00',
        b'\x39\xdc\x1f\x80\xcb\x01\x00\x00',
        b'\x19\xdd\x1f\x80\x00\x00\x00\x00',
        b'\x8c\xde\x1f\x80\xba\x04\x00\x00',
        b'\xfb\xdf\x1f\x80\x46\x00\x00\x00',
    ],
    "ESP_05": [
        b'\x90\x80\x64\x00\x00\x00\xe7\x10',
        b'\xf4\x81\x64\x00\x00\x00\xe7\x10',
        b'\x90\x82\x63\x00\x00\x00\xe8\x10',
        b'\xa0\x83\x63\x00\x00\x00\xe6\x10',
        b'\xe7\x84\x63\x00\x00\x00\xe8\x10',
        b'\x2e\x85\x78\x04\x00\x00\xea\x30',
        b'\x7b\x86\x63\x00\x00\x00\xe6\x10',
        b'\x71\x87\x79\x04\x00\x00\xd0\x30',
        b'\x50\x88\x79\x04\x00\x00\xea\x30',
        b'\x81\x89\x64\x00\x00\x00\xe1\x10',
        b'\x6a\x8a\x68\x00\x00\x04\xd0\x10',
        b'\x17\x8b\x6a\x04\x00\x00\xe6\x10',
        b'\xc7\x8c\x63\x00\x00\x00\xd1\x10',
        b'\x53\x8d\x64\x04\x00\x00\xe2\x10',
        b'\x24\x8e\x63\x00\x00\x00\xe7\x10',
        b'\x3f\x8f\x82\x04\x00\x00\xe6\x30',
    ],
}
