// HMAC-SHA256 of the optional message authentication (common/src/auth.c) against the seven
// HMAC-SHA-256 vectors of RFC 4231, and the sign/verify of an encoded message's last 32 bytes.
#include <gtest/gtest.h>

#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <sys/stat.h>
#include <unistd.h>
#include <vector>

#include "pendulum/auth.h"
#include "pendulum_force_cmd_t.h"

namespace {

std::string hex(const uint8_t *p, size_t n)
{
    std::string s;
    char b[3];
    for (size_t i = 0; i < n; i++) {
        std::snprintf(b, sizeof b, "%02x", p[i]);
        s += b;
    }
    return s;
}

std::vector<uint8_t> bytes(const std::string &s) { return {s.begin(), s.end()}; }

struct Vector {
    std::vector<uint8_t> key, data;
    std::string mac;   // RFC 4231 section 4, HMAC-SHA-256 (case 5: its first 128 bits)
};

}  // namespace

TEST(Auth, Rfc4231Vectors)
{
    std::vector<uint8_t> k4;
    for (int i = 1; i <= 25; i++) {
        k4.push_back((uint8_t)i);
    }
    const std::vector<Vector> v = {
        {std::vector<uint8_t>(20, 0x0b), bytes("Hi There"),
         "b0344c61d8db38535ca8afceaf0bf12b881dc200c9833da726e9376c2e32cff7"},
        {bytes("Jefe"), bytes("what do ya want for nothing?"),
         "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843"},
        {std::vector<uint8_t>(20, 0xaa), std::vector<uint8_t>(50, 0xdd),
         "773ea91e36800e46854db8ebd09181a72959098b3ef8c122d9635514ced565fe"},
        {k4, std::vector<uint8_t>(50, 0xcd),
         "82558a389a443c0ea4cc819899f2083a85f0faa3e578f8077a2e3ff46729665b"},
        {std::vector<uint8_t>(20, 0x0c), bytes("Test With Truncation"),
         "a3b6167473100ee06e0c796c2955552b"},
        {std::vector<uint8_t>(131, 0xaa),
         bytes("Test Using Larger Than Block-Size Key - Hash Key First"),
         "60e431591ee0b67f0d8a26aacbf5b77f8e0bc6213728c5140546040f0ee37f54"},
        {std::vector<uint8_t>(131, 0xaa),
         bytes("This is a test using a larger than block-size key and a larger than block-size "
               "data. The key needs to be hashed before being used by the HMAC algorithm."),
         "9b09ffa71b942fcb27635fbcd5b0e944bfdc63644f0713938a7f51535c3a35e2"},
    };
    for (size_t i = 0; i < v.size(); i++) {
        uint8_t out[AUTH_MAC_LEN];
        auth_hmac_sha256(v[i].key.data(), v[i].key.size(), v[i].data.data(), v[i].data.size(),
                         out);
        EXPECT_EQ(hex(out, AUTH_MAC_LEN).substr(0, v[i].mac.size()), v[i].mac)
            << "RFC 4231 test case " << i + 1;
        // The prepared key of sign/verify gives the same MAC, and again for a second message.
        struct auth_key k;
        auth_key_set(&k, v[i].key.data(), v[i].key.size());
        for (int twice = 0; twice < 2; twice++) {
            std::vector<uint8_t> msg = v[i].data;
            msg.resize(msg.size() + AUTH_MAC_LEN);
            auth_sign(&k, msg.data(), msg.size());
            EXPECT_EQ(hex(msg.data() + v[i].data.size(), AUTH_MAC_LEN).substr(0, v[i].mac.size()),
                      v[i].mac) << "case " << i + 1 << " pass " << twice;
        }
    }
}

TEST(Auth, SignedMessageVerifiesAndAnyChangeFails)
{
    struct auth_key k, other;
    const std::vector<uint8_t> key(32, 0x5a), key2(32, 0x5b);
    auth_key_set(&k, key.data(), key.size());
    auth_key_set(&other, key2.data(), key2.size());
    pendulum_force_cmd_t m = {};
    m.seq = 7;
    m.force = 40.0;
    m.enable = 1;
    m.source_id = 0x1234;
    uint8_t buf[160];
    const int len = pendulum_force_cmd_t_encode(buf, 0, sizeof buf, &m);
    ASSERT_GT(len, AUTH_MAC_LEN);
    EXPECT_FALSE(auth_verify(&k, buf, (size_t)len)) << "an unsigned message verifies";
    auth_sign(&k, buf, (size_t)len);
    EXPECT_TRUE(auth_verify(&k, buf, (size_t)len));
    EXPECT_FALSE(auth_verify(&other, buf, (size_t)len)) << "another key verifies";
    for (int i = 0; i < len; i++) {
        for (int bit = 0; bit < 8; bit++) {
            buf[i] ^= (uint8_t)(1u << bit);
            EXPECT_FALSE(auth_verify(&k, buf, (size_t)len)) << "byte " << i << " bit " << bit;
            buf[i] ^= (uint8_t)(1u << bit);
        }
    }
    EXPECT_FALSE(auth_verify(&k, buf, (size_t)len - 1));
    EXPECT_FALSE(auth_verify(&k, buf, 10));
    // The decoder still reads the signed message: the MAC is an ordinary field.
    pendulum_force_cmd_t d;
    ASSERT_EQ(pendulum_force_cmd_t_decode(buf, 0, len, &d), len);
    EXPECT_EQ(d.force, 40.0);
}

TEST(Auth, OffVerifiesEverythingAndSignsNothing)
{
    struct auth_key k;
    char msg[256];
    ASSERT_EQ(auth_key_load(&k, "", msg, sizeof msg), 0);
    EXPECT_FALSE(k.on);
    uint8_t buf[40] = {1, 2, 3};
    auth_sign(&k, buf, sizeof buf);
    for (int i = 3; i < 40; i++) {
        EXPECT_EQ(buf[i], 0);
    }
    EXPECT_TRUE(auth_verify(&k, buf, sizeof buf));
}

TEST(Auth, KeyFileRules)
{
    char msg[512];
    struct auth_key k;
    char dir[] = "/tmp/pendulum-auth-XXXXXX";
    ASSERT_NE(mkdtemp(dir), nullptr);
    const std::string good = std::string(dir) + "/key", short_ = std::string(dir) + "/short";
    FILE *f = std::fopen(good.c_str(), "wb");
    std::fwrite("0123456789abcdef0123456789abcdef", 1, 32, f);
    std::fclose(f);
    f = std::fopen(short_.c_str(), "wb");
    std::fwrite("0123456789", 1, 10, f);
    std::fclose(f);
    chmod(good.c_str(), 0600);  // a key file is its owner's alone (AKeyFileMustBeTheReadersAlone)
    chmod(short_.c_str(), 0600);

    EXPECT_EQ(auth_key_load(&k, good.c_str(), msg, sizeof msg), 0) << msg;
    EXPECT_TRUE(k.on);
    EXPECT_EQ(auth_key_load(&k, short_.c_str(), msg, sizeof msg), -1);
    EXPECT_FALSE(k.on);
    EXPECT_NE(std::string(msg).find("16 to 4096 bytes"), std::string::npos) << msg;
    EXPECT_EQ(auth_key_load(&k, dir, msg, sizeof msg), -1) << "a directory as key";
    EXPECT_EQ(auth_key_load(&k, (std::string(dir) + "/none").c_str(), msg, sizeof msg), -1);

    // A bare name is a systemd credential (LoadCredential=): found in $CREDENTIALS_DIRECTORY.
    unsetenv("CREDENTIALS_DIRECTORY");
    EXPECT_EQ(auth_key_load(&k, "key", msg, sizeof msg), -1);
    EXPECT_NE(std::string(msg).find("CREDENTIALS_DIRECTORY"), std::string::npos) << msg;
    setenv("CREDENTIALS_DIRECTORY", dir, 1);
    EXPECT_EQ(auth_key_load(&k, "key", msg, sizeof msg), 0) << msg;
    EXPECT_TRUE(k.on);
    unsetenv("CREDENTIALS_DIRECTORY");
    std::remove(good.c_str());
    std::remove(short_.c_str());
    rmdir(dir);
}

namespace {

// A folder of the test's own, removed with everything in it.
struct TempDir {
    std::string path;
    TempDir()
    {
        char d[] = "/tmp/pendulum-auth-XXXXXX";
        EXPECT_NE(mkdtemp(d), nullptr);
        path = d;
    }
    ~TempDir() { EXPECT_EQ(std::system(("rm -rf '" + path + "'").c_str()), 0); }
    // A file of @p bytes, mode 0600 (the rules of KeyFilePermissions below aside).
    std::string file(const std::string &name, const std::vector<uint8_t> &bytes) const
    {
        const std::string p = path + "/" + name;
        FILE *f = std::fopen(p.c_str(), "wb");
        EXPECT_NE(f, nullptr);
        if (!bytes.empty()) {
            EXPECT_EQ(std::fwrite(bytes.data(), 1, bytes.size(), f), bytes.size());
        }
        std::fclose(f);
        EXPECT_EQ(chmod(p.c_str(), 0600), 0);
        return p;
    }
};

std::vector<uint8_t> key_bytes(size_t n)
{
    std::vector<uint8_t> k(n);
    for (size_t i = 0; i < n; i++) {
        k[i] = (uint8_t)(i * 131 + 7);  // every byte counts: no run a truncation would keep
    }
    return k;
}

// The MAC a loaded key gives a message, against the same bytes set directly.
bool loaded_key_is(const struct auth_key &k, const std::vector<uint8_t> &bytes)
{
    uint8_t a[64] = "the same message under both keys", b[64];
    std::memcpy(b, a, sizeof a);
    struct auth_key direct;
    auth_key_set(&direct, bytes.data(), bytes.size());
    auth_sign(&k, a, sizeof a);
    auth_sign(&direct, b, sizeof b);
    return std::memcmp(a, b, sizeof a) == 0;
}

}  // namespace

TEST(Auth, KeyLengthBoundaries)
{
    TempDir d;
    char msg[512];
    struct auth_key k;
    for (size_t n : {(size_t)AUTH_KEY_MIN, (size_t)AUTH_KEY_MIN + 1, (size_t)AUTH_KEY_MAX - 1,
                     (size_t)AUTH_KEY_MAX}) {
        const std::vector<uint8_t> bytes = key_bytes(n);
        ASSERT_EQ(auth_key_load(&k, d.file("ok", bytes).c_str(), msg, sizeof msg), 0)
            << n << " bytes: " << msg;
        EXPECT_TRUE(k.on);
        // The key is the file's bytes, every one of them (the MAC under it tells).
        EXPECT_TRUE(loaded_key_is(k, bytes)) << n << " bytes";
        std::vector<uint8_t> other = bytes;
        other.back() ^= 1;
        EXPECT_FALSE(loaded_key_is(k, other)) << n << " bytes: the last byte was not read";
    }
    for (size_t n : {(size_t)0, (size_t)1, (size_t)AUTH_KEY_MIN - 1, (size_t)AUTH_KEY_MAX + 1,
                     (size_t)AUTH_KEY_MAX + 4096}) {
        k.on = 1;
        EXPECT_EQ(auth_key_load(&k, d.file("bad", key_bytes(n)).c_str(), msg, sizeof msg), -1)
            << n << " bytes accepted";
        EXPECT_FALSE(k.on) << n << " bytes";
        EXPECT_NE(std::string(msg).find("16 to 4096 bytes"), std::string::npos) << msg;
    }
    // The limits are the ones the message and the help name.
    EXPECT_EQ(AUTH_KEY_MIN, 16);
    EXPECT_EQ(AUTH_KEY_MAX, 4096);
}

namespace {

// Another user's uid: one no account of this machine is likely to hold.
constexpr uid_t kOtherUid = 54321;

int load(const std::string &path, std::string *why)
{
    char msg[512] = "";
    struct auth_key k;
    k.on = 1;
    const int rc = auth_key_load(&k, path.c_str(), msg, sizeof msg);
    EXPECT_EQ(k.on, rc == 0) << path;
    *why = msg;
    return rc;
}

}  // namespace

TEST(Auth, AKeyFileMustBeTheReadersAlone)
{
    TempDir d;
    std::string why;
    const std::string key = d.file("key", key_bytes(32));
    EXPECT_EQ(load(key, &why), 0) << why;
    for (mode_t ok : {0600, 0400, 0700}) {
        ASSERT_EQ(chmod(key.c_str(), ok), 0);
        EXPECT_EQ(load(key, &why), 0) << std::oct << ok << ": " << why;
    }
    // Any access for group or others, as ssh refuses a private key; the reason names the mode
    // and the cure.
    for (mode_t bad : {0640, 0604, 0644, 0660, 0620, 0602, 0610, 0601, 0440}) {
        ASSERT_EQ(chmod(key.c_str(), bad), 0);
        EXPECT_EQ(load(key, &why), -1) << std::oct << bad << " accepted";
        char mode[8];
        std::snprintf(mode, sizeof mode, "%04o", (unsigned)bad);
        EXPECT_NE(why.find(mode), std::string::npos) << why;
        EXPECT_NE(why.find("chmod 600"), std::string::npos) << why;
    }
    ASSERT_EQ(chmod(key.c_str(), 0600), 0);
    // A symbolic link to a good key: the key file itself must be named.
    const std::string link = d.path + "/link";
    ASSERT_EQ(symlink(key.c_str(), link.c_str()), 0);
    EXPECT_EQ(load(link, &why), -1);
    EXPECT_NE(why.find("symbolic link"), std::string::npos) << why;
    // A FIFO in the key's place is refused at once, not waited on.
    const std::string fifo = d.path + "/fifo";
    ASSERT_EQ(mkfifo(fifo.c_str(), 0600), 0);
    EXPECT_EQ(load(fifo, &why), -1);
    EXPECT_NE(why.find("not a regular file"), std::string::npos) << why;
}

TEST(Auth, AKeyFileOfAnotherUserIsRefused)
{
    TempDir d;
    std::string why;
    const std::string key = d.file("key", key_bytes(32));
    if (chown(key.c_str(), kOtherUid, (gid_t)-1) != 0) {
        GTEST_SKIP() << "missing: root (chown to another user: " << std::strerror(errno) << ")";
    }
    EXPECT_EQ(load(key, &why), -1);
    EXPECT_NE(why.find("owned by uid 54321"), std::string::npos) << why;
    // Its group another's too, or only that: the owner is what counts.
    ASSERT_EQ(chown(key.c_str(), geteuid(), kOtherUid), 0);
    EXPECT_EQ(load(key, &why), 0) << why;
}

TEST(Auth, ASystemdCredentialIsTakenAsSystemdLaysItOut)
{
    // systemd copies LoadCredential= files into $CREDENTIALS_DIRECTORY 0400 or 0440, owned by
    // root or by the service's user (for a DynamicUser, root owns them and the group reads):
    // neither the mode nor the owner refuses a credential.
    TempDir d;
    std::string why;
    const std::string cred = d.file("pendulum-hmac", key_bytes(32));
    setenv("CREDENTIALS_DIRECTORY", d.path.c_str(), 1);
    for (mode_t m : {0400, 0440}) {
        ASSERT_EQ(chmod(cred.c_str(), m), 0);
        EXPECT_EQ(load("pendulum-hmac", &why), 0) << std::oct << m << ": " << why;
        // The same file named by its path is a key file, and 0440 is refused there.
        EXPECT_EQ(load(cred, &why), m == 0400 ? 0 : -1) << std::oct << m << ": " << why;
    }
    if (chown(cred.c_str(), kOtherUid, kOtherUid) == 0) {
        EXPECT_EQ(load("pendulum-hmac", &why), 0) << "owned by another user: " << why;
        EXPECT_EQ(load(cred, &why), -1) << "by its path";
    }
    // Its other rules hold: a credential is a regular file of 16 to 4096 bytes.
    d.file("short", key_bytes(AUTH_KEY_MIN - 1));
    EXPECT_EQ(load("short", &why), -1);
    EXPECT_EQ(load("missing", &why), -1);
    unsetenv("CREDENTIALS_DIRECTORY");
}
