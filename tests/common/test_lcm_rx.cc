// The project's own reader of LCM's udpm wire format (common/src/lcm_rx.c), fed real datagrams:
// loopback multicast in a network namespace of this test's own, from plain UDP sockets that
// write LCM's two forms as liblcm's lcm_udpm.c (lcm_udpm_publish) writes them, and from liblcm
// itself. Every datagram goes through the module's real path: recvmmsg, the kernel's receive
// time and drop count, the header checks, reassembly, msg_check, the handler.
//
// The wire format (lcm/udpm_util.h), every field big-endian:
//   short "LC02": magic, msg_seqno, channel with its NUL, the message;
//   fragment "LC03": magic, msg_seqno, msg_size, fragment_offset, fragment_no (16 bits),
//   fragments_in_msg (16 bits); fragment 0 then carries the channel with its NUL; then data.
// liblcm fragments a message when channel + NUL + message exceed its short limit, fragment 0
// carrying fragment_size - (channel + NUL) bytes of it and every other fragment_size bytes;
// on Linux that limit is 65499 bytes, far above every message of ours, so the fragments here
// are cut as liblcm cuts them but smaller (as LCM on macOS, 1423 bytes a fragment, or any
// sender with a smaller limit would).
#include <gtest/gtest.h>

#include <arpa/inet.h>
#include <net/if.h>
#include <net/route.h>
#include <netinet/in.h>
#include <poll.h>
#include <sched.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <memory>
#include <numeric>
#include <random>
#include <string>
#include <vector>

#include <lcm/lcm.h>

// C names a function after its struct (lcm_rx_counters); C++ warns that one hides the other.
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wshadow"
#include "pendulum/lcm_rx.h"
#pragma GCC diagnostic pop
#include "pendulum/msg_guard.h"
#include "pendulum/os.h"
#include "pendulum_ctrl_status_t.h"
#include "pendulum_q8_sample_t.h"

namespace {

using Bytes = std::vector<uint8_t>;

constexpr char kGroup[] = "239.255.76.67";
constexpr uint16_t kPort = 7667;
constexpr char kUrl[] = "udpm://239.255.76.67:7667?ttl=0";
constexpr char kQ8[] = "PENDULUM_Q8";
constexpr char kCtrl[] = "PENDULUM_CTRL";

// ---- the network namespace: this process's own, lo up, a multicast route on it ----

std::string netns_error;

bool private_netns()
{
    static int done = 0;  // 1 ready, -1 failed
    if (done) {
        return done > 0;
    }
    done = -1;
    if (unshare(CLONE_NEWNET) != 0) {
        netns_error = std::string("unshare(CLONE_NEWNET): ") + std::strerror(errno);
        return false;
    }
    const int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    struct ifreq ifr = {};
    std::strcpy(ifr.ifr_name, "lo");
    if (fd < 0 || ioctl(fd, SIOCGIFFLAGS, &ifr) != 0) {
        netns_error = std::string("SIOCGIFFLAGS lo: ") + std::strerror(errno);
        return false;
    }
    ifr.ifr_flags = (short)(ifr.ifr_flags | IFF_UP);
    if (ioctl(fd, SIOCSIFFLAGS, &ifr) != 0) {
        netns_error = std::string("SIOCSIFFLAGS lo up: ") + std::strerror(errno);
        return false;
    }
    // 239.0.0.0/8 dev lo, as tools/lib sets it up for every LCM test.
    struct rtentry rt = {};
    auto *dst = reinterpret_cast<sockaddr_in *>(&rt.rt_dst);
    auto *mask = reinterpret_cast<sockaddr_in *>(&rt.rt_genmask);
    dst->sin_family = mask->sin_family = AF_INET;
    dst->sin_addr.s_addr = htonl(0xef000000u);
    mask->sin_addr.s_addr = htonl(0xff000000u);
    rt.rt_flags = RTF_UP;
    char lo[] = "lo";
    rt.rt_dev = lo;
    if (ioctl(fd, SIOCADDRT, &rt) != 0) {
        netns_error = std::string("SIOCADDRT 239.0.0.0/8 dev lo: ") + std::strerror(errno);
        return false;
    }
    close(fd);
    done = 1;
    return true;
}

// ---- the two forms, byte for byte as lcm_udpm_publish writes them ----

void put32(Bytes &b, uint32_t v)
{
    for (int s = 24; s >= 0; s -= 8) {
        b.push_back((uint8_t)(v >> s));
    }
}

void put16(Bytes &b, uint16_t v)
{
    b.push_back((uint8_t)(v >> 8));
    b.push_back((uint8_t)v);
}

void put_channel(Bytes &b, const std::string &channel)
{
    b.insert(b.end(), channel.begin(), channel.end());
    b.push_back(0);
}

Bytes short_dgram(uint32_t seqno, const std::string &channel, const Bytes &msg)
{
    Bytes b;
    put32(b, 0x4c433032u);  // "LC02"
    put32(b, seqno);
    put_channel(b, channel);
    b.insert(b.end(), msg.begin(), msg.end());
    return b;
}

// One "LC03" datagram; @p channel only in fragment 0 (nullptr: leave it out, a bad fragment 0).
Bytes frag_dgram(uint32_t seqno, uint32_t msg_size, uint32_t offset, uint16_t no, uint16_t count,
                 const char *channel, const uint8_t *data, size_t len)
{
    Bytes b;
    put32(b, 0x4c433033u);  // "LC03"
    put32(b, seqno);
    put32(b, msg_size);
    put32(b, offset);
    put16(b, no);
    put16(b, count);
    if (channel) {
        put_channel(b, channel);
    }
    b.insert(b.end(), data, data + len);
    return b;
}

// @p msg cut into fragments as lcm_udpm_publish cuts it, @p fragment_size bytes a fragment.
std::vector<Bytes> fragments(uint32_t seqno, const std::string &channel, const Bytes &msg,
                             int fragment_size)
{
    const int payload = (int)channel.size() + 1 + (int)msg.size();
    const int n = payload / fragment_size + (payload % fragment_size ? 1 : 0);
    std::vector<Bytes> out;
    const int first = fragment_size - ((int)channel.size() + 1);
    out.push_back(frag_dgram(seqno, (uint32_t)msg.size(), 0, 0, (uint16_t)n, channel.c_str(),
                             msg.data(), (size_t)first));
    int off = first;
    for (int no = 1; no < n; no++) {
        const int len = std::min(fragment_size, (int)msg.size() - off);
        out.push_back(frag_dgram(seqno, (uint32_t)msg.size(), (uint32_t)off, (uint16_t)no,
                                 (uint16_t)n, nullptr, msg.data() + off, (size_t)len));
        off += len;
    }
    EXPECT_EQ(off, (int)msg.size());
    return out;
}

// ---- real messages of the project's types ----

Bytes q8_message(int64_t seq)
{
    pendulum_q8_sample_t m = {};
    m.utime = 1700000000000000LL + seq;
    m.seq = seq;
    m.enc_cart = (int32_t)(1000 + seq);
    m.enc_pend = -2048;
    m.source_id = 0x1234;
    Bytes b((size_t)pendulum_q8_sample_t_encoded_size(&m));
    EXPECT_EQ(pendulum_q8_sample_t_encode(b.data(), 0, (int)b.size(), &m), (int)b.size());
    return b;
}

// A status message; with the longest strings its type allows it is msg_max_size() long.
Bytes ctrl_message(int64_t seq, bool longest = false)
{
    std::string mode = longest ? std::string(msg_layouts[MSG_CTRL_STATUS].string_max[0], 'M')
                               : "BALANCE";
    std::string reason = longest ? std::string(msg_layouts[MSG_CTRL_STATUS].string_max[1], 'r')
                                 : "rod upright";
    pendulum_ctrl_status_t m = {};
    m.utime = 1700000000000000LL + seq;
    m.seq = seq;
    m.mode = PENDULUM_CTRL_STATUS_T_MODE_BALANCE;
    m.mode_name = mode.data();
    m.reason = reason.data();
    // Fields from the head to the tail vary with seq: two messages differ in every fragment.
    const double v = (double)seq;
    for (int i = 0; i < 4; i++) {
        m.x_ref[i] = v + i, m.x_est[i] = 2 * v + i, m.dx[i] = 3 * v + i;
    }
    for (int i = 0; i < 5; i++) {
        m.khat[i] = 4 * v + i;
    }
    m.t_ref = m.u_ff = m.period = m.latency_max_us = m.compute_max_us = v;
    m.periods = m.swingups = m.loop_page_faults = m.source_start = m.msgs_replayed = seq;
    m.sample_to_force_p50_us = m.sample_age_max_us = m.card_period = v;
    m.phase_locks = seq;
    Bytes b((size_t)pendulum_ctrl_status_t_encoded_size(&m));
    EXPECT_EQ(pendulum_ctrl_status_t_encode(b.data(), 0, (int)b.size(), &m), (int)b.size());
    return b;
}

// ---- a sender: a UDP socket of its own port, to the group, looped back to the receiver ----

class Sender {
  public:
    explicit Sender(uint16_t port = 0)
    {
        fd_ = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
        EXPECT_GE(fd_, 0);
        // From 127.0.0.1 and a port of its own: the receiver tells senders apart by both.
        sockaddr_in a = {};
        a.sin_family = AF_INET;
        a.sin_port = htons(port);
        a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
        EXPECT_EQ(bind(fd_, reinterpret_cast<sockaddr *>(&a), sizeof a), 0) << std::strerror(errno);
        in_addr lo = {htonl(INADDR_LOOPBACK)};
        EXPECT_EQ(setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_IF, &lo, sizeof lo), 0);
        const unsigned char ttl = 0, loop = 1;
        EXPECT_EQ(setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_TTL, &ttl, sizeof ttl), 0);
        EXPECT_EQ(setsockopt(fd_, IPPROTO_IP, IP_MULTICAST_LOOP, &loop, sizeof loop), 0);
    }
    ~Sender() { close(fd_); }
    Sender(const Sender &) = delete;
    Sender &operator=(const Sender &) = delete;

    void send(const Bytes &d)
    {
        sockaddr_in to = {};
        to.sin_family = AF_INET;
        to.sin_port = htons(kPort);
        inet_pton(AF_INET, kGroup, &to.sin_addr);
        ASSERT_EQ(sendto(fd_, d.data(), d.size(), 0, reinterpret_cast<sockaddr *>(&to), sizeof to),
                  (ssize_t)d.size())
            << std::strerror(errno);
        sent_++;
    }
    void send(const std::vector<Bytes> &ds)
    {
        for (const Bytes &d : ds) {
            send(d);
        }
    }
    int64_t sent() const { return sent_; }

  private:
    int fd_ = -1;
    int64_t sent_ = 0;
};

// ---- the receiver under test ----

struct Got {
    std::string channel;
    Bytes data;
    int64_t recv_utime;
};

void on_message(const lcm_recv_buf_t *rbuf, const char *channel, void *user)
{
    auto *got = static_cast<std::vector<Got> *>(user);
    const auto *p = static_cast<const uint8_t *>(rbuf->data);
    got->push_back({channel, Bytes(p, p + rbuf->data_size), rbuf->recv_utime});
}

class LcmRx : public ::testing::Test {
  protected:
    void SetUp() override
    {
        if (!private_netns()) {
            GTEST_SKIP() << "missing: netns (a network namespace of the test's own needs root: "
                         << netns_error << ")";
        }
        open(kUrl);
    }
    void TearDown() override
    {
        if (rx_) {
            lcm_rx_close(rx_.get());
        }
    }

    void open(const char *url)
    {
        if (rx_) {
            lcm_rx_close(rx_.get());
        }
        rx_ = std::make_unique<lcm_rx>();
        const char *why = lcm_rx_open(rx_.get(), url);
        ASSERT_EQ(why, nullptr) << why;
        ASSERT_EQ(lcm_rx_subscribe(rx_.get(), kQ8, MSG_Q8_SAMPLE, on_message, &got_), 0);
        ASSERT_EQ(lcm_rx_subscribe(rx_.get(), kCtrl, MSG_CTRL_STATUS, on_message, &got_), 0);
        got_.clear();
    }

    // Drains until the receiver has read every datagram the senders sent (@p datagrams in
    // all since open), or a second has passed. @return messages delivered by this call.
    int drain(int64_t datagrams)
    {
        int n = 0;
        const int64_t end = os_mono_ns() + 1000000000LL;
        while (counters().datagrams < datagrams && os_mono_ns() < end) {
            pollfd p = {lcm_rx_fd(rx_.get()), POLLIN, 0};
            if (poll(&p, 1, 50) == 1) {
                n += lcm_rx_drain(rx_.get(), 0);
            }
        }
        EXPECT_EQ(counters().datagrams, datagrams) << "datagrams sent but never read";
        return n;
    }

    const struct lcm_rx_counters &counters() const { return *lcm_rx_counters(rx_.get()); }

    // Every counter but datagrams and delivered, for "nothing else happened" checks.
    static std::vector<int64_t> drops(const struct lcm_rx_counters &c)
    {
        return {c.not_lcm,       c.foreign,           c.oversized,    c.malformed,
                c.fragments_bad, c.reassemblies_lost, c.kernel_drops, c.drains_cut};
    }

    std::unique_ptr<lcm_rx> rx_;
    std::vector<Got> got_;
};

const std::vector<int64_t> kNoDrops(8, 0);

}  // namespace

TEST_F(LcmRx, WholeMessagesArriveAsSentWithTheKernelsReceiveTime)
{
    Sender s;
    const int64_t before = os_wall_us();
    const Bytes q8 = q8_message(1), ctrl = ctrl_message(2);
    s.send(short_dgram(0, kQ8, q8));
    s.send(short_dgram(1, kCtrl, ctrl));
    EXPECT_EQ(drain(2), 2);
    const int64_t after = os_wall_us();
    ASSERT_EQ(got_.size(), 2u);
    EXPECT_EQ(got_[0].channel, kQ8);
    EXPECT_EQ(got_[0].data, q8);
    EXPECT_EQ(got_[1].channel, kCtrl);
    EXPECT_EQ(got_[1].data, ctrl);
    for (const Got &g : got_) {
        EXPECT_GE(g.recv_utime, before - 1000);  // SO_TIMESTAMPNS, CLOCK_REALTIME, us
        EXPECT_LE(g.recv_utime, after + 1000);
    }
    EXPECT_EQ(counters().delivered, 2);
    EXPECT_EQ(drops(counters()), kNoDrops);
    // The longest legal message of the type passes; one byte more is refused before any copy.
    Bytes longest = ctrl_message(3, true);
    ASSERT_EQ((int)longest.size(), msg_max_size(MSG_CTRL_STATUS));
    s.send(short_dgram(2, kCtrl, longest));
    longest.push_back(0);
    s.send(short_dgram(3, kCtrl, longest));
    EXPECT_EQ(drain(4), 1);
    ASSERT_EQ(got_.size(), 3u);
    EXPECT_EQ(got_[2].data.size(), longest.size() - 1);
    EXPECT_EQ(counters().oversized, 1);
    EXPECT_EQ(lcm_rx_dropped(rx_.get(), kCtrl), 1);
    EXPECT_EQ(lcm_rx_dropped(rx_.get(), kQ8), 0);
}

TEST_F(LcmRx, LiblcmsOwnPublisherIsRead)
{
    // The real writer: liblcm's udpm provider (publish only: it opens no receive socket).
    lcm_t *lcm = lcm_create(kUrl);
    ASSERT_NE(lcm, nullptr);
    const Bytes q8 = q8_message(7), ctrl = ctrl_message(8);
    ASSERT_EQ(lcm_publish(lcm, kQ8, q8.data(), (unsigned)q8.size()), 0);
    ASSERT_EQ(lcm_publish(lcm, kCtrl, ctrl.data(), (unsigned)ctrl.size()), 0);
    // A message liblcm fragments (over 65499 bytes on Linux) claims far more than the type's
    // bound: fragment 0 is refused as oversized, the others as a message nobody here takes.
    const Bytes huge(70000, 0x5a);
    ASSERT_EQ(lcm_publish(lcm, kCtrl, huge.data(), (unsigned)huge.size()), 0);
    lcm_destroy(lcm);
    EXPECT_EQ(drain(4), 2);
    ASSERT_EQ(got_.size(), 2u);
    EXPECT_EQ(got_[0].data, q8);
    EXPECT_EQ(got_[1].data, ctrl);
    EXPECT_EQ(counters().oversized, 1);
    EXPECT_EQ(counters().foreign, 1);
    EXPECT_EQ(counters().fragments_bad + counters().reassemblies_lost, 0);
}

TEST_F(LcmRx, FragmentsInOrderAndInAnyOrderMakeTheMessage)
{
    Sender s;
    const Bytes msg = ctrl_message(5, true);  // the longest, in 100-byte fragments
    std::vector<Bytes> f = fragments(40, kCtrl, msg, 100);
    ASSERT_GE(f.size(), 6u);
    int64_t sent = 0;
    s.send(f);
    sent += (int64_t)f.size();
    EXPECT_EQ(drain(sent), 1);
    ASSERT_EQ(got_.size(), 1u);
    EXPECT_EQ(got_[0].data, msg);
    EXPECT_EQ(got_[0].channel, kCtrl);

    // Reversed (fragment 0 last), then shuffled: each message once, as it was sent.
    std::mt19937 rng(19);
    for (int round = 0; round < 20; round++) {
        const Bytes m = ctrl_message(100 + round, round % 2 == 0);
        f = fragments((uint32_t)(41 + round), kCtrl, m, 64 + 16 * (round % 5));
        if (round == 0) {
            std::reverse(f.begin(), f.end());
        } else {
            std::shuffle(f.begin(), f.end(), rng);
        }
        s.send(f);
        sent += (int64_t)f.size();
        EXPECT_EQ(drain(sent), 1) << "round " << round;
        ASSERT_EQ(got_.size(), (size_t)round + 2);
        EXPECT_EQ(got_.back().data, m) << "round " << round;
    }
    EXPECT_EQ(counters().delivered, 21);
    EXPECT_EQ(drops(counters()), kNoDrops);
}

TEST_F(LcmRx, AMissingFragmentLosesTheMessageAndIsCounted)
{
    Sender s;
    int64_t sent = 0;
    // LCM_RX_FRAG_SLOTS + 1 messages, each without its fragment 2: the first is pushed out.
    for (int i = 0; i <= LCM_RX_FRAG_SLOTS; i++) {
        std::vector<Bytes> f = fragments((uint32_t)(10 + i), kCtrl, ctrl_message(i), 100);
        f.erase(f.begin() + 2);
        s.send(f);
        sent += (int64_t)f.size();
    }
    EXPECT_EQ(drain(sent), 0);
    EXPECT_TRUE(got_.empty());
    EXPECT_EQ(counters().reassemblies_lost, 1);
    // The missing fragment of the newest one completes it; the rest stay lost.
    std::vector<Bytes> last =
        fragments((uint32_t)(10 + LCM_RX_FRAG_SLOTS), kCtrl, ctrl_message(LCM_RX_FRAG_SLOTS), 100);
    s.send(last[2]);
    EXPECT_EQ(drain(++sent), 1);
    ASSERT_EQ(got_.size(), 1u);
    EXPECT_EQ(got_[0].data, ctrl_message(LCM_RX_FRAG_SLOTS));
    // The same sequence number for another message (another size) while one is in
    // reassembly: the old one is lost, the new one is reassembled.
    std::vector<Bytes> a = fragments(77, kCtrl, ctrl_message(1), 100);
    std::vector<Bytes> b = fragments(77, kCtrl, ctrl_message(2, true), 100);
    s.send(a[0]);
    s.send(b);
    sent += 1 + (int64_t)b.size();
    EXPECT_EQ(drain(sent), 1);
    ASSERT_EQ(got_.size(), 2u);
    EXPECT_EQ(got_[1].data, ctrl_message(2, true));
    EXPECT_EQ(counters().reassemblies_lost, 2);
    EXPECT_EQ(counters().fragments_bad, 0);
}

TEST_F(LcmRx, AFragmentPastItsMessagesSizeIsRefusedAndNeverCopied)
{
    Sender s;
    const Bytes msg = ctrl_message(9);
    const uint32_t size = (uint32_t)msg.size();
    std::vector<Bytes> f = fragments(50, kCtrl, msg, 100);
    const size_t n = f.size();
    ASSERT_GE(n, 3u);
    // The last fragment with one byte more than the message has room for (the offset is
    // right, the payload runs past the claimed size): refused, the message never completes.
    Bytes over = f.back();
    over.push_back(0xee);
    f.back() = over;
    s.send(f);
    int64_t sent = (int64_t)n;
    EXPECT_EQ(drain(sent), 0);
    EXPECT_EQ(counters().fragments_bad, 1);
    EXPECT_TRUE(got_.empty());
    // Past the end in other ways: an offset at the size with data, beyond the size, near 4 GiB
    // (offset + length wraps around in 32 bits), beyond the reassembly buffer.
    const uint8_t data[64] = {1, 2, 3};
    const uint32_t offsets[] = {size, size + 1, 0xffffffc0u, 0xfffffffful, LCM_RX_MSG_MAX};
    for (uint32_t off : offsets) {
        s.send(frag_dgram(51, size, off, 1, 3, nullptr, data, sizeof data));
        sent++;
    }
    // A fragment 0 whose data alone is longer than its message.
    s.send(frag_dgram(52, 10, 0, 0, 2, kCtrl, data, sizeof data));
    sent++;
    EXPECT_EQ(drain(sent), 0);
    EXPECT_EQ(counters().fragments_bad, 1 + 5 + 1);
    EXPECT_TRUE(got_.empty());
    // The slot of message 50 still waits for its last fragment: sent right, it completes,
    // and holds none of the refused bytes.
    std::vector<Bytes> again = fragments(50, kCtrl, msg, 100);
    s.send(again.back());
    EXPECT_EQ(drain(++sent), 1);
    ASSERT_EQ(got_.size(), 1u);
    EXPECT_EQ(got_[0].data, msg);
    EXPECT_EQ(counters().reassemblies_lost, 0);
}

TEST_F(LcmRx, FragmentsThatDoNotTileTheirMessageAreRefused)
{
    Sender s;
    const Bytes msg = ctrl_message(11);
    const uint32_t size = (uint32_t)msg.size();
    int64_t sent = 0;
    // Two fragments that each fit, but leave a gap: the message would hold bytes nobody sent.
    s.send(frag_dgram(60, size, 0, 0, 2, kCtrl, msg.data(), 100));
    s.send(frag_dgram(60, size, 120, 1, 2, nullptr, msg.data() + 120, size - 120));
    // Two that overlap and leave the end short.
    s.send(frag_dgram(61, size, 0, 0, 2, kCtrl, msg.data(), 100));
    s.send(frag_dgram(61, size, 90, 1, 2, nullptr, msg.data() + 90, size - 100));
    // Two that tile from the start but stop short of the size.
    s.send(frag_dgram(64, size, 0, 0, 2, kCtrl, msg.data(), 100));
    s.send(frag_dgram(64, size, 100, 1, 2, nullptr, msg.data() + 100, size - 110));
    // Fragment 1 before fragment 0 in the message: out of their order.
    s.send(frag_dgram(62, size, size - 100, 0, 2, kCtrl, msg.data() + size - 100, 100));
    s.send(frag_dgram(62, size, 0, 1, 2, nullptr, msg.data(), size - 100));
    sent += 8;
    EXPECT_EQ(drain(sent), 0);
    EXPECT_TRUE(got_.empty());
    EXPECT_EQ(counters().fragments_bad, 4);
    // The same bytes cut right are one message.
    s.send(frag_dgram(63, size, 0, 0, 2, kCtrl, msg.data(), 100));
    s.send(frag_dgram(63, size, 100, 1, 2, nullptr, msg.data() + 100, size - 100));
    sent += 2;
    EXPECT_EQ(drain(sent), 1);
    ASSERT_EQ(got_.size(), 1u);
    EXPECT_EQ(got_[0].data, msg);
}

TEST_F(LcmRx, DuplicateFragmentsAreCountedAndChangeNothing)
{
    Sender s;
    const Bytes msg = ctrl_message(12);
    std::vector<Bytes> f = fragments(70, kCtrl, msg, 100);
    // Fragment 1 twice, the second with other bytes: the first is kept, the copy counted.
    Bytes forged = f[1];
    forged.back() ^= 0xff;
    s.send(f[0]);
    s.send(f[1]);
    s.send(forged);
    for (size_t i = 2; i < f.size(); i++) {
        s.send(f[i]);
    }
    EXPECT_EQ(drain((int64_t)f.size() + 1), 1);
    ASSERT_EQ(got_.size(), 1u);
    EXPECT_EQ(got_[0].data, msg);
    EXPECT_EQ(counters().fragments_bad, 1);
    EXPECT_EQ(counters().reassemblies_lost, 0);
}

TEST_F(LcmRx, InterleavedMessagesOfOneAndOfTwoSendersAreKeptApart)
{
    Sender s1, s2;
    const Bytes a = ctrl_message(21), b = ctrl_message(22, true), c = ctrl_message(23);
    // s1 sends messages 80 and 81 fragment by fragment in turn; s2 sends its own message 80
    // (the same number, another sender) in between.
    const std::vector<Bytes> fa = fragments(80, kCtrl, a, 90), fb = fragments(81, kCtrl, b, 90),
                             fc = fragments(80, kCtrl, c, 90);
    const size_t n = std::max({fa.size(), fb.size(), fc.size()});
    for (size_t i = 0; i < n; i++) {
        if (i < fa.size()) {
            s1.send(fa[i]);
        }
        if (i < fc.size()) {
            s2.send(fc[fc.size() - 1 - i]);
        }
        if (i < fb.size()) {
            s1.send(fb[i]);
        }
        if (i == 1) {
            s1.send(short_dgram(82, kQ8, q8_message(3)));  // a whole message in between
        }
    }
    const int64_t sent = s1.sent() + s2.sent();
    EXPECT_EQ(drain(sent), 4);
    ASSERT_EQ(got_.size(), 4u);
    std::vector<Bytes> ctrl;
    for (const Got &g : got_) {
        if (g.channel == kCtrl) {
            ctrl.push_back(g.data);
        } else {
            EXPECT_EQ(g.data, q8_message(3));
        }
    }
    ASSERT_EQ(ctrl.size(), 3u);
    for (const Bytes &m : {a, b, c}) {
        EXPECT_EQ(std::count(ctrl.begin(), ctrl.end(), m), 1);
    }
    EXPECT_EQ(drops(counters()), kNoDrops);
}

TEST_F(LcmRx, OversizedClaimsAreRefusedBeforeAnyCopy)
{
    Sender s;
    int64_t sent = 0;
    const Bytes q8 = q8_message(1);
    // A short message one byte longer than its type's largest.
    Bytes longer = q8;
    longer.resize((size_t)msg_max_size(MSG_Q8_SAMPLE) + 1);
    s.send(short_dgram(1, kQ8, longer));
    // A datagram longer than the receive buffer: the kernel truncates it (MSG_TRUNC).
    s.send(short_dgram(2, kQ8, Bytes(LCM_RX_DGRAM_MAX + 100, 0)));
    // Fragment 0 claiming one byte more than the type's largest, and 128 MiB.
    const uint8_t data[32] = {};
    s.send(frag_dgram(3, (uint32_t)msg_max_size(MSG_CTRL_STATUS) + 1, 0, 0, 2, kCtrl, data, 32));
    s.send(frag_dgram(4, 128u << 20, 0, 0, 2, kCtrl, data, 32));
    // On the small type's channel, a claim the large one would allow: each channel its own.
    s.send(frag_dgram(5, (uint32_t)msg_max_size(MSG_Q8_SAMPLE) + 1, 0, 0, 2, kQ8, data, 32));
    sent += 5;
    EXPECT_EQ(drain(sent), 0);
    EXPECT_EQ(counters().oversized, 5);
    EXPECT_EQ(lcm_rx_dropped(rx_.get(), kQ8), 3);
    EXPECT_EQ(lcm_rx_dropped(rx_.get(), kCtrl), 2);
    // Fragment 0 with a claim its channel allows, in a datagram longer than the receive
    // buffer (MSG_TRUNC): refused as oversized, as a short one is.
    s.send(frag_dgram(6, 200, 0, 0, 2, kCtrl, Bytes(LCM_RX_DGRAM_MAX, 1).data(),
                      LCM_RX_DGRAM_MAX));
    EXPECT_EQ(drain(++sent), 0);
    EXPECT_EQ(counters().oversized, 6);
    EXPECT_EQ(counters().fragments_bad, 0);
    // A later fragment claiming more than any subscription takes: no message of ours.
    s.send(frag_dgram(7, (uint32_t)msg_max_size(MSG_CTRL_STATUS) + 1, 100, 1, 2, nullptr, data,
                      32));
    EXPECT_EQ(drain(++sent), 0);
    EXPECT_EQ(counters().foreign, 1);
    EXPECT_EQ(counters().fragments_bad + counters().reassemblies_lost + counters().delivered, 0);
    // Fragments of a message that claims just the type's largest are taken.
    const Bytes longest = ctrl_message(2, true);
    s.send(fragments(8, kCtrl, longest, 300));
    sent += (int64_t)fragments(8, kCtrl, longest, 300).size();
    EXPECT_EQ(drain(sent), 1);
    ASSERT_EQ(got_.size(), 1u);
    EXPECT_EQ(got_[0].data, longest);
}

TEST_F(LcmRx, AnUncheckedSubscriptionTakesAnyLengthUpToItsBuffer)
{
    // The handler judges the message itself, up to LCM_RX_MSG_MAX bytes of a short message.
    open(kUrl);
    std::vector<Got> raw;
    ASSERT_EQ(lcm_rx_subscribe_unchecked(rx_.get(), "RAW", MSG_Q8_SAMPLE, on_message, &raw), 0);
    Sender s;
    s.send(short_dgram(1, "RAW", Bytes(LCM_RX_MSG_MAX, 7)));
    s.send(short_dgram(2, "RAW", Bytes(LCM_RX_MSG_MAX + 1, 7)));
    s.send(short_dgram(3, "RAW", Bytes(3, 7)));  // too short for its type: still the handler's
    EXPECT_EQ(drain(3), 2);
    ASSERT_EQ(raw.size(), 2u);
    EXPECT_EQ(raw[0].data.size(), (size_t)LCM_RX_MSG_MAX);
    EXPECT_EQ(raw[1].data.size(), 3u);
    EXPECT_EQ(counters().oversized, 1);
    EXPECT_EQ(counters().malformed, 0);
}

TEST_F(LcmRx, MalformedMessagesOnASubscribedChannelAreCounted)
{
    Sender s;
    Bytes q8 = q8_message(1);
    q8.pop_back();  // a field short
    s.send(short_dgram(1, kQ8, q8));
    Bytes ctrl = ctrl_message(1);
    // The first string's length (after utime, seq, mode: 8 + 8 + 8 + 1) claims 200 characters.
    ctrl[25] = 0, ctrl[26] = 0, ctrl[27] = 0, ctrl[28] = 200;
    s.send(short_dgram(2, kCtrl, ctrl));
    s.send(fragments(3, kCtrl, ctrl, 100));
    const int64_t sent = 2 + (int64_t)fragments(3, kCtrl, ctrl, 100).size();
    EXPECT_EQ(drain(sent), 0);
    EXPECT_EQ(counters().malformed, 3);
    EXPECT_EQ(lcm_rx_dropped(rx_.get(), kQ8), 1);
    EXPECT_EQ(lcm_rx_dropped(rx_.get(), kCtrl), 2);
    EXPECT_TRUE(got_.empty());
}

TEST_F(LcmRx, ForeignChannelsAreCountedNotDelivered)
{
    Sender s;
    const Bytes q8 = q8_message(1);
    // Another channel, a prefix of ours, ours with a tail, ours in other case, the empty name.
    for (const char *ch : {"OTHER", "PENDULUM_Q", "PENDULUM_Q8X", "pendulum_q8", ""}) {
        s.send(short_dgram(1, ch, q8));
    }
    // A fragmented message of another channel, fragment 0 first.
    s.send(fragments(2, "OTHER", ctrl_message(1), 100));
    const int64_t sent = s.sent();
    EXPECT_EQ(drain(sent), 0);
    EXPECT_TRUE(got_.empty());
    EXPECT_EQ(counters().foreign, 5 + 1);
    EXPECT_EQ(counters().not_lcm + counters().oversized + counters().malformed, 0);
}

TEST_F(LcmRx, JunkIsNotLcmAndBreaksNothing)
{
    Sender s;
    const Bytes q8 = q8_message(1);
    s.send(Bytes{});                                 // empty
    s.send(Bytes{'L', 'C', '0', '2', 0, 0, 0});      // shorter than the short header
    s.send(Bytes{'L', 'C', '0', '4', 0, 0, 0, 1, 'A', 0, 1, 2});  // another magic
    Bytes no_nul = short_dgram(1, std::string(LCM_RX_CHANNEL_MAX + 1, 'C'), q8);
    no_nul[8 + LCM_RX_CHANNEL_MAX + 1] = 'C';        // a channel name without its NUL in time
    s.send(no_nul);
    Bytes cut = short_dgram(1, "PENDULUM_Q8", {});
    cut.pop_back();                                  // the channel's NUL missing at the end
    s.send(cut);
    Bytes fr = frag_dgram(1, 100, 0, 1, 2, nullptr, nullptr, 0);
    fr.resize(19);                                   // a fragment header cut short
    s.send(fr);
    const uint8_t name[8] = {'P', 'E', 'N', 'D', 'U', 'L', 'U', 'M'};
    Bytes f0 = frag_dgram(2, 100, 0, 0, 2, nullptr, name, sizeof name);  // fragment 0, no NUL
    s.send(f0);
    std::mt19937 rng(7);
    for (int i = 0; i < 50; i++) {                   // random bytes of random lengths
        Bytes r((size_t)(rng() % 300));
        for (uint8_t &x : r) {
            x = (uint8_t)rng();
        }
        if (r.size() >= 4) {
            r[0] = 'X';  // never a magic by chance
        }
        s.send(r);
    }
    // And a real message after all of it.
    s.send(short_dgram(3, kQ8, q8));
    EXPECT_EQ(drain(s.sent()), 1);
    ASSERT_EQ(got_.size(), 1u);
    EXPECT_EQ(got_[0].data, q8);
    EXPECT_EQ(counters().not_lcm, s.sent() - 1);
}

TEST_F(LcmRx, BadFragmentHeadersAreCounted)
{
    Sender s;
    const uint8_t data[16] = {};
    const uint32_t size = 200;
    s.send(frag_dgram(1, size, 0, 0, 0, kCtrl, data, sizeof data));    // no fragments
    s.send(frag_dgram(2, size, 0, 0, 65, kCtrl, data, sizeof data));   // more than 64
    s.send(frag_dgram(3, size, 16, 2, 2, nullptr, data, sizeof data)); // number past the count
    s.send(frag_dgram(4, 0, 0, 0, 1, kCtrl, nullptr, 0));              // an empty message
    EXPECT_EQ(drain(4), 0);
    EXPECT_EQ(counters().fragments_bad, 4);
    EXPECT_TRUE(got_.empty());
}

TEST_F(LcmRx, TheKernelsDropsAreCounted)
{
    // A receive buffer of a few datagrams (SO_RCVBUFFORCE as root), flooded before a drain,
    // twice: the count is the socket's running total, not a sum of what each datagram says.
    open("udpm://239.255.76.67:7667?ttl=0&recv_buf_size=4096");
    Sender s;
    constexpr int kFlood = 200;
    int64_t read_first = 0;
    for (int round = 0; round < 2; round++) {
        for (int i = 0; i < kFlood; i++) {
            s.send(short_dgram((uint32_t)i, kQ8, q8_message(i)));
        }
        usleep(50000);  // the loopback backlog handed every datagram to the socket, or dropped it
        const int first = lcm_rx_drain(rx_.get(), 0);
        ASSERT_GT(first, 0);
        ASSERT_LT(first, kFlood) << "the buffer held the whole flood: nothing dropped to count";
        read_first += first;
        // The next datagram queued carries the socket's drop count (SO_RXQ_OVFL): every
        // datagram sent was either read or dropped by the kernel, and the counter says which.
        const Bytes marker = q8_message(1000 + round);
        s.send(short_dgram(999, kQ8, marker));
        const int64_t end = os_mono_ns() + 1000000000LL;
        while ((got_.empty() || got_.back().data != marker) && os_mono_ns() < end) {
            pollfd p = {lcm_rx_fd(rx_.get()), POLLIN, 0};
            if (poll(&p, 1, 50) == 1) {
                lcm_rx_drain(rx_.get(), 0);
            }
        }
        ASSERT_FALSE(got_.empty());
        ASSERT_EQ(got_.back().data, marker);
        EXPECT_EQ(counters().kernel_drops + counters().datagrams, s.sent()) << "round " << round;
    }
    EXPECT_GT(counters().kernel_drops, kFlood);  // both floods lost most of theirs
    EXPECT_EQ(counters().delivered, counters().datagrams);
    std::printf("two floods of %d: %lld read at once, the kernel dropped %lld\n", kFlood,
                (long long)read_first, (long long)counters().kernel_drops);
}

TEST_F(LcmRx, ADrainStopsAtItsTimeLimitAndHandleOneTakesOneMessage)
{
    Sender s;
    for (int i = 0; i < 3 * LCM_RX_BATCH; i++) {
        s.send(short_dgram((uint32_t)i, kQ8, q8_message(i)));
    }
    pollfd p = {lcm_rx_fd(rx_.get()), POLLIN, 0};
    ASSERT_EQ(poll(&p, 1, 1000), 1);
    usleep(20000);  // every datagram queued
    // A limit already passed: one batch, then the drain stops and says so.
    EXPECT_EQ(lcm_rx_drain(rx_.get(), 1), LCM_RX_BATCH);
    EXPECT_EQ(counters().drains_cut, 1);
    EXPECT_EQ(lcm_rx_handle_one(rx_.get()), 1);
    EXPECT_EQ(counters().datagrams, LCM_RX_BATCH + 1);
    EXPECT_EQ(lcm_rx_drain(rx_.get(), 0), 2 * LCM_RX_BATCH - 1);
    EXPECT_EQ(lcm_rx_handle_one(rx_.get()), 0);
    ASSERT_EQ(got_.size(), (size_t)(3 * LCM_RX_BATCH));
    for (int i = 0; i < 3 * LCM_RX_BATCH; i++) {
        EXPECT_EQ(got_[(size_t)i].data, q8_message(i)) << i;  // in the order sent
    }
}

TEST_F(LcmRx, OpenRefusesWhatItCannotReceive)
{
    lcm_rx r;
    for (const char *url : {"tcpq://127.0.0.1:7700", "mpudpm://239.255.76.67:7667",
                            "udpm://239.255.76.67:7667?ttl=x", "udpm://10.0.0.1:7667",
                            "udpm://239.255.76.67:0", "udpm://239.255.76.67:70000",
                            "udpm://239.255.76.67:76x7", "udpm://not-an-address:7667"}) {
        EXPECT_NE(lcm_rx_open(&r, url), nullptr) << url;
        EXPECT_EQ(lcm_rx_fd(&r), -1) << url;
    }
    lcm_rx_close(&r);
    // As liblcm takes it: no target is its default group and port.
    EXPECT_EQ(lcm_rx_open(&r, "udpm://"), nullptr);
    EXPECT_GE(lcm_rx_fd(&r), 0);
    lcm_rx_close(&r);
    // A subscription table that is full, a channel name too long.
    lcm_rx *x = rx_.get();
    EXPECT_EQ(lcm_rx_subscribe(x, std::string(LCM_RX_CHANNEL_MAX + 1, 'c').c_str(), MSG_Q8_SAMPLE,
                               on_message, &got_),
              -1);
    EXPECT_EQ(lcm_rx_subscribe(x, std::string(LCM_RX_CHANNEL_MAX, 'c').c_str(), MSG_Q8_SAMPLE,
                               on_message, &got_),
              0);
    EXPECT_EQ(lcm_rx_subscribe(x, "D", MSG_DRIVE_STATUS, on_message, &got_), 0);
    EXPECT_EQ(lcm_rx_subscribe(x, "E", MSG_DRIVE_STATUS, on_message, &got_), -1);
}
