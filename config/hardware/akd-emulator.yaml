# The hardware path of config/hardware/akd.yaml against the virtual rig first: the same profile
# (included below: commissioning verify, drive.profile akd with its whole-millisecond 0x60C2 rule,
# the 2 ms period, the PDO map, the heartbeats, the units), with only two things changed:
#
# - the bus: the rig instead of can0. Default: python-can `virtual` (the rig in the same process);
#   for the rig as its own process over SocketCAN add --interface socketcan --channel vcan0 to both:
#     stewart-hil rig --config config/hardware/akd-emulator.yaml --interface socketcan --channel vcan0
#     stewart-hil drives configure --config config/hardware/akd-emulator.yaml --interface socketcan --channel vcan0
#     stewart-hil run --config config/hardware/akd-emulator.yaml --interface socketcan --channel vcan0 --dry-run --lockstep
# - the expected identity: the emulator's own. It does not pretend to be a Kollmorgen drive: its
#   0x1018 vendor id is 0x5348494C ("SHIL", not a CiA-assigned id), product code 0x00414B44
#   ("AKD"), and 0x1008 reads "stewart-hil AKD emulator" (config/eds/stewart_hil_emulator.eds).
#   The identity check is the same code; only the expected values come from here.
#
# The emulator does not store parameters (it has no 0x1010): after every start of the rig run
# `drives configure` once (`--store` then says "node N does not support storing parameters").
# `stewart-hil sim` builds a fresh rig each time: with this profile add --set can.commissioning=write.
include: akd.yaml
can:
  interface: virtual
  channel: stewart-hil-akd
  identity:
    device_type: 0x00020192    # the same as the AKD's
    vendor_id: 0x5348494C      # the emulator's ("SHIL"), not Kollmorgen's 0x6A
    product_code: 0x00414B44   # the emulator's ("AKD")
