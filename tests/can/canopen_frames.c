/*
 * Prints one frame of every kind the drive link uses, built by common/src/canopen.c, with the
 * values it carries: one JSON object a line, {"frame": name, "id": n, "data": "hex", ...}.
 * tests/can/test_can_files.py decodes them through the DBC and packs the PDOs with python
 * canopen from the EDS, so that the C codec and the two files keep each other honest.
 */
#include <stdio.h>

#include "drive_can.h"
#include "pendulum/canopen.h"

static void print(const char *name, const struct co_frame *f, const char *fields)
{
    printf("{\"frame\": \"%s\", \"id\": %u, \"data\": \"", name, (unsigned)f->id);
    for (int i = 0; i < f->len; i++)
        printf("%02x", f->data[i]);
    printf("\", \"fields\": {%s}}\n", fields);
}

int main(void)
{
    struct co_frame f;
    char buf[256];
    const int node = 1;

    co_nmt_encode(&f, CO_NMT_START, node);
    print("NMT", &f, "\"Command\": 1, \"NodeId\": 1");
    co_sync_encode(&f, 240);
    print("SYNC", &f, "\"Counter\": 240");
    struct co_emcy e = {CO_EMCY_RPDO_TIMEOUT, 0x11, {1, 2, 3, 4, 5}};
    co_emcy_encode(&f, node, &e);
    snprintf(buf, sizeof buf, "\"ErrorCode\": %u, \"ErrorRegister\": 17, \"Vendor\": %llu",
             CO_EMCY_RPDO_TIMEOUT, 0x0504030201ull);
    print("EMCY", &f, buf);
    struct co_rpdo1 r = {0x000F, -412, 0x89ABCDEFu};
    co_rpdo1_encode(&f, node, &r);
    snprintf(buf, sizeof buf, "\"Controlword\": 15, \"TargetTorque\": -412, \"SampleSeq\": %u",
             0x89ABCDEFu);
    print("RPDO1", &f, buf);
    struct co_tpdo1 t = {0x0237, -1000, 0x2310, CO_MODE_CST, 0xEF};
    co_tpdo1_encode(&f, node, &t);
    print("TPDO1", &f, "\"Statusword\": 567, \"TorqueActual\": -1000, \"ErrorCode\": 8976, "
                       "\"ModeDisplay\": 10, \"SampleSeqEcho\": 239");
    struct co_sdo s = {CO_SDO_DOWNLOAD_REQ, CO_OD_MODES_OF_OPERATION, 0, 1, CO_MODE_CST};
    co_sdo_encode(&f, node, &s);
    print("SDO_RX", &f, "\"Command\": 47, \"Index\": 24672, \"SubIndex\": 0, \"Data\": 10");
    s = (struct co_sdo){CO_SDO_UPLOAD_RESP, CO_OD_RPDO1_MAP, 3, 4, co_rpdo1_map[2]};
    co_sdo_encode(&f, node, &s);
    snprintf(buf, sizeof buf, "\"Command\": 67, \"Index\": 5632, \"SubIndex\": 3, \"Data\": %u",
             co_rpdo1_map[2]);
    print("SDO_TX", &f, buf);
    co_heartbeat_encode(&f, node, CO_STATE_OPERATIONAL);
    print("Heartbeat_Drive", &f, "\"NmtState\": 5");
    co_heartbeat_encode(&f, 127, CO_STATE_OPERATIONAL);
    print("Heartbeat_Bridge", &f, "\"NmtState\": 5");

    /* The mapping the bridge writes at boot, for the EDS to be checked against. */
    printf("{\"rpdo1_map\": [");
    for (int i = 0; i < CO_RPDO1_NMAP; i++)
        printf("%s%u", i ? ", " : "", co_rpdo1_map[i]);
    printf("], \"tpdo1_map\": [");
    for (int i = 0; i < CO_TPDO1_NMAP; i++)
        printf("%s%u", i ? ", " : "", co_tpdo1_map[i]);
    printf("]}\n");

    /* The emulated drive's dictionary, row by row, for the EDS to be checked against. */
    for (size_t i = 0; i < dcan_object_count(); i++) {
        uint16_t index;
        uint8_t sub, size;
        int writable;
        dcan_object(i, &index, &sub, &size, &writable);
        printf("{\"object\": %u, \"sub\": %u, \"size\": %u, \"writable\": %s}\n", index, sub,
               size, writable ? "true" : "false");
    }
    return 0;
}
