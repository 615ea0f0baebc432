/* omni-bridge's servo tick, in C: what the HD scheduler's real-time thread runs each tick,
 * with no Python and no GIL on that thread (a Python callback waits for the GIL behind any
 * other Python thread: milliseconds, and a servo loop that runs late disables the device).
 *
 * Each tick, for every device, inside its frame: the joints, buttons, the device's own tip
 * position and motor temperatures, the calibration check, force output checked on (and
 * turned on again only when an explicit reset asks, servo_reenable_force), the
 * torque of the newest fresh enabled command (or zero) through the dual joint map,
 * clamped to the unit's continuous rating with a peak allowed for a bounded time (an i²t
 * budget per joint, charged over the measured interval between ticks), and
 * HD_CURRENT_JOINT_TORQUE. The HD errors queued since the last
 * tick are drained and classified first, and again before a calibration update, so that
 * the update's own drain never takes an error it did not raise. Every servo_rate /
 * loop_rate ticks a byte on wake_fd tells the Python side to publish a state.
 *
 * The Python side (omni_bridge/servo.py, bridge.py) does the protocol: the intake decodes
 * and orders commands (omni_hil.protocol.device_side) and hands the newest to this tick
 * through servo_set_command (a seqlock); the publisher reads the tick's reading
 * (servo_get_reading) and encodes and puts the state. Which command a tick applies is
 * servo_choose: the rule of omni_hil/protocol/device_side.py DeviceSide.choose, which
 * tests/omni_bridge/test_servo.py holds this against over random inputs.
 *
 * Layout: every field 8 bytes (no padding); omni_bridge/servo.py mirrors it and checks
 * servo_sizeof(). Built by setuptools at install (an ext-module loaded by ctypes, not a
 * Python module: no Python API is used). */
#define _GNU_SOURCE                 /* cpu_set_t, sched_setaffinity: the servo thread's CPUs */
#include <errno.h>
#include <math.h>
#include <sched.h>
#include <stdint.h>
#include <string.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

typedef unsigned int HHD, HDenum, HDerror, HDCallbackCode;
typedef unsigned char HDboolean;
typedef struct { HDerror errorCode; int internalErrorCode; HHD hHD; } HDErrorInfo;

#define HD_SUCCESS 0x0000
#define HD_CALLBACK_CONTINUE 1
#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_POSITION 0x2050
#define HD_CURRENT_JOINT_ANGLES 0x2100
#define HD_MOTOR_TEMPERATURE 0x2605
#define HD_CURRENT_JOINT_TORQUE 0x2703
#define HD_FORCE_OUTPUT 0x4000
#define HD_CALIBRATION_OK 0x5000
#define HD_CALIBRATION_NEEDS_UPDATE 0x5001
#define HD_CALIBRATION_ENCODER_RESET 1

/* omni_hil/protocol/wire.py */
#define FLAG_WATCHDOG (1 << 0)
#define FLAG_TORQUE_ON (1 << 1)
#define FLAG_CLAMPED (1 << 3)
#define FAULT_MOTOR_TEMP (1u << 2)
#define FAULT_COMM (1u << 3)
#define FAULT_CALIBRATION (1u << 4)
#define FAULT_FORCE_OFF (1u << 5)         /* wire.FAULT_FORCE_OFF */

#define SERVO_MAX_DEV 4
#define SERVO_ERRORS 64
#define SERVO_HIST 2048             /* callback duration histogram: 1 µs bins, the last one open */
#define SERVO_TEMPS 8               /* HD_MOTOR_TEMPERATURE writes up to 6 doubles */

struct hd_api {                     /* the HD functions the tick calls, from the loaded library */
    void (*make_current)(HHD);
    void (*begin_frame)(HHD);
    void (*end_frame)(HHD);
    void (*get_doublev)(HDenum, double *);
    void (*get_integerv)(HDenum, int *);
    void (*set_doublev)(HDenum, const double *);
    HDenum (*check_calibration)(void);
    void (*update_calibration)(HDenum);
    HDErrorInfo (*get_error)(void);
    HDboolean (*is_enabled)(HDenum);
    void (*enable)(HDenum);
};

struct servo_command {              /* the newest command, from the intake (seqlock) */
    uint64_t version;               /* odd while servo_set_command writes */
    int64_t answers_seq;            /* -1: none yet */
    int64_t answered_tx_ns;         /* when the state it answers was sent */
    int64_t enable;
    double torque_nm[3];            /* paper frame */
};

struct servo_reading {              /* the last tick's reading, for the publisher (seqlock) */
    uint64_t version;
    int64_t tick;
    int64_t buttons;
    int64_t calibration;
    int64_t flags;                  /* wire FLAG_* of the tick */
    int64_t faults;                 /* latched wire FAULT_* */
    double q_hd[3];                 /* HD joint angles [rad] */
    double position_mm[3];          /* the device's own tip position (HD_CURRENT_POSITION) [mm] */
    double applied_nm[3];           /* the torque applied, paper frame [N·m] */
    double temperature[SERVO_TEMPS];
};

struct servo_dev {
    /* set before the scheduler starts */
    int64_t handle;
    int64_t watchdog_ns;
    int64_t base_flags;
    int64_t calibration_style;      /* the tick's update style (auto, inkwell); 0: none. Never an encoder reset */
    int64_t torque_allowed;         /* 0: torque refused (the pose interlock), the rest runs */
    int64_t read_temperature;       /* 0: the library has no HD_MOTOR_TEMPERATURE (probed at open) */
    double to_hd[9];                /* τ_hd [mN·m] = to_hd · τ [N·m], row-major (1000 Lᵀ) */
    double to_paper[9];             /* its inverse, for the applied torque [N·m per mN·m] */
    double continuous_mnm[3];       /* the clamp with the budget spent [mN·m], HD frame */
    double peak_mnm[3];             /* the clamp while budget is left [mN·m] */
    double budget_mnm2s[3];         /* i²t budget above continuous [(mN·m)²·s] */
    double warm_fraction;           /* a motor temperature at or above this: FAULT_MOTOR_TEMP */
    /* the tick's */
    uint64_t faults;                /* latched FAULT_* (servo_clear_faults clears it) */
    uint64_t force_reenable;        /* 1: an explicit reset asks for force output on again (servo_reenable_force) */
    uint64_t force_reenables;       /* the times the tick turned force output on again */
    uint64_t watchdog_ticks, clamped_ticks, budget_limited_ticks, force_off_ticks;
    double i2t_mnm2s[3];
    double held_mnm[3];             /* the torque the last tick set, held until this one [mN·m] */
    double temperature_peak;
    double temperature_min[6], temperature_max[6];  /* per motor over the run (servo.py starts them at ±inf) */
    double torque_on_s;             /* how long a commanded torque was on (TORQUE_ON ticks × their interval) [s] */
    uint64_t cmd_writer;            /* the command's writer lock: 1 while one writer holds it */
    struct servo_command cmd;
    struct servo_command last_cmd;  /* the tick's own copy of the last consistent command */
    struct servo_reading reading;
};

struct servo_error { int64_t code, internal, handle, tick; };

struct servo {
    int64_t servo_period_ns;
    int64_t ticks_per_state;
    int64_t ndev;
    int64_t force;                  /* 0: never set a torque (--check-pose) */
    int64_t wake_fd;                /* a byte per state to publish, and on a fatal error; -1: none */
    int64_t start_ns;               /* the first tick's start */
    int64_t last_t0_ns;             /* the last tick's start */
    int64_t interval_max_ns;        /* the longest interval between two ticks' starts */
    int64_t last_state_seq;
    int64_t zero_ticks_left;        /* -1: running; >0: stopping, ticks of zero to go; 0: stopped */
    int64_t fatal;                  /* the first fatal HD error code; 0: none */
    int64_t rt_priority;            /* >0: the servo thread alone at SCHED_FIFO this, from its first tick */
    uint64_t rt_cpus;               /* bit i: CPU i for the servo thread, from its first tick; 0: left as it is */
    int64_t servo_tid;              /* the servo thread's id, once its first tick ran */
    int64_t rt_priority_errno;      /* why SCHED_FIFO was refused; 0: set, or not asked */
    int64_t rt_cpus_errno;          /* why the CPUs were refused; 0: set, or not asked */
    uint64_t callbacks, overruns, states;
    uint64_t errors_n;              /* errors recorded, the newest SERVO_ERRORS in the ring */
    uint64_t max_ns;
    uint64_t fatal_codes[16];       /* fatal HD error codes (0 ends the list): omni_bridge/device.py */
    uint64_t loop_end_codes[8];     /* the fatal codes that end the loop even from a calibration call (0 ends) */
    uint64_t fault_map[32];         /* (HD error code, FAULT_* bits) pairs, 0 ends; others: FAULT_COMM */
    struct hd_api api;
    struct servo_error errors[SERVO_ERRORS];
    uint64_t hist[SERVO_HIST];
    struct servo_dev dev[SERVO_MAX_DEV];
};

size_t servo_sizeof(void) { return sizeof(struct servo); }

static int64_t now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (int64_t)t.tv_sec * 1000000000 + t.tv_nsec;
}

/* ------------------------------------------------------------- the device side's rule */
/* DeviceSide.choose: no command, or one that answers a state sent longer ago than the
 * watchdog: zero, WATCHDOG. A fresh one without ENABLE, or any latched fault: zero. Else
 * its torque, TORQUE_ON. Returns the flags; out gets the torque. */
int64_t servo_choose(const struct servo_command *c, int64_t now, int64_t watchdog_ns, uint64_t faults,
                     int64_t base_flags, double out[3]) {
    out[0] = out[1] = out[2] = 0.0;
    if (c->answers_seq < 0 || now - c->answered_tx_ns > watchdog_ns) return base_flags | FLAG_WATCHDOG;
    if (!c->enable || faults) return base_flags;
    memcpy(out, c->torque_nm, sizeof c->torque_nm);
    return base_flags | FLAG_TORQUE_ON;
}

/* The clamp in the device's frame: the peak while the joint's i²t budget lasts, the
 * continuous rating once it is spent. The budget fills with (τ² − τ_cont²)·dt and drains
 * below the continuous rating, never below zero, where τ is the torque the last tick set
 * and dt how long it was held: the measured interval since that tick (a late callback
 * holds its torque longer than a period; a scheduler measured at 1019 Hz for 1 kHz holds
 * it shorter). Then this tick's torque is clamped and held. Returns 1 when any joint was
 * limited. */
int servo_clamp(struct servo_dev *d, const double tau_nm[3], double dt_s, double hd_mnm[3], double applied_nm[3]) {
    int clamped = 0;
    for (int j = 0; j < 3; j++) {
        double cont = d->continuous_mnm[j], held = d->held_mnm[j];
        double e = d->i2t_mnm2s[j] + (held * held - cont * cont) * dt_s;
        d->i2t_mnm2s[j] = e > 0.0 ? e : 0.0;
        double v = d->to_hd[3 * j] * tau_nm[0] + d->to_hd[3 * j + 1] * tau_nm[1] + d->to_hd[3 * j + 2] * tau_nm[2];
        double lim = d->i2t_mnm2s[j] < d->budget_mnm2s[j] ? d->peak_mnm[j] : cont;
        if (!isfinite(v)) { v = 0.0; clamped = 1; }
        else if (v > lim) { if (lim < d->peak_mnm[j] && v > cont) d->budget_limited_ticks++; v = lim; clamped = 1; }
        else if (v < -lim) { if (lim < d->peak_mnm[j] && -v > cont) d->budget_limited_ticks++; v = -lim; clamped = 1; }
        hd_mnm[j] = v;
        d->held_mnm[j] = v;
    }
    if (!clamped) { memcpy(applied_nm, tau_nm, 3 * sizeof(double)); return 0; }
    for (int j = 0; j < 3; j++)
        applied_nm[j] = d->to_paper[3 * j] * hd_mnm[0] + d->to_paper[3 * j + 1] * hd_mnm[1] + d->to_paper[3 * j + 2] * hd_mnm[2];
    return 1;
}

/* ------------------------------------------------------------------------ seqlocks */
/* The command and the reading are each a seqlock: a struct whose first field is a version,
 * odd while its one writer copies the rest in. A reader retries until it copied the whole
 * struct between two equal even versions, at most `tries` times (0: it gave up). A seqlock
 * has one writer at a time: the reading's is the tick; the command's writers (Zenoh's
 * callback threads, which ctypes runs without the GIL) take cmd_writer first, or two of
 * them interleaved would leave the version odd for good, or even in the middle of a write. */
static void seq_write(void *dst, const void *src, size_t n) {
    uint64_t *version = (uint64_t *)dst;
    uint64_t v = __atomic_load_n(version, __ATOMIC_RELAXED);
    __atomic_store_n(version, v + 1, __ATOMIC_RELAXED);
    __atomic_thread_fence(__ATOMIC_RELEASE);
    memcpy((char *)dst + sizeof(uint64_t), (const char *)src + sizeof(uint64_t), n - sizeof(uint64_t));
    __atomic_store_n(version, v + 2, __ATOMIC_RELEASE);
}

static int seq_read(const void *src, void *dst, size_t n, int tries) {
    const uint64_t *version = (const uint64_t *)src;
    for (int i = 0; i < tries; i++) {
        uint64_t v1 = __atomic_load_n(version, __ATOMIC_ACQUIRE);
        if (v1 & 1) continue;
        memcpy(dst, src, n);
        __atomic_thread_fence(__ATOMIC_ACQUIRE);
        if (__atomic_load_n(version, __ATOMIC_RELAXED) == v1) return 1;
    }
    return 0;
}

/* The writers' lock: a spin on a word that yields the CPU while another writer holds it
 * (the writers are ordinary threads; the tick never takes it, it only reads). */
static void writer_lock(uint64_t *lock) {
    while (__atomic_exchange_n(lock, 1, __ATOMIC_ACQUIRE))
        while (__atomic_load_n(lock, __ATOMIC_RELAXED)) sched_yield();
}

static void writer_unlock(uint64_t *lock) { __atomic_store_n(lock, 0, __ATOMIC_RELEASE); }

/* ------------------------------------------------------------ the Python side's calls */
void servo_set_command(struct servo_dev *d, int64_t answers_seq, int64_t answered_tx_ns, int64_t enable,
                       double t0, double t1, double t2) {
    struct servo_command c = {0, answers_seq, answered_tx_ns, enable, {t0, t1, t2}};
    writer_lock(&d->cmd_writer);
    seq_write(&d->cmd, &c, sizeof c);
    writer_unlock(&d->cmd_writer);
}

void servo_clear_faults(struct servo_dev *d) { __atomic_store_n(&d->faults, 0, __ATOMIC_SEQ_CST); }

/* An explicit reset (the daemon's, after the operator's `ctl reset`): the device's next
 * frame turns force output on again if the library had turned it off. Nothing else does:
 * force output off after a safety event stays off until someone resets. */
void servo_reenable_force(struct servo_dev *d) { __atomic_store_n(&d->force_reenable, 1, __ATOMIC_SEQ_CST); }

/* The tick's read: a writer preempted mid-write gives up after 1000 tries (the caller keeps
 * its last copy); the publisher's may wait longer, the tick never stops mid-write. */
static int read_command(struct servo_dev *d, struct servo_command *out) {
    return seq_read(&d->cmd, out, sizeof *out, 1000);
}

int servo_get_reading(struct servo_dev *d, struct servo_reading *out) {
    return seq_read(&d->reading, out, sizeof *out, 100000);
}

/* --------------------------------------------------------------------- the HD errors */
static int is_fatal(const struct servo *s, HDerror code) {
    for (int i = 0; i < 16 && s->fatal_codes[i]; i++)
        if (s->fatal_codes[i] == code) return 1;
    return 0;
}

static uint32_t fault_bits(const struct servo *s, HDerror code) {
    for (int i = 0; i + 1 < 32 && s->fault_map[i]; i += 2)
        if (s->fault_map[i] == code) return (uint32_t)s->fault_map[i + 1];
    return FAULT_COMM;
}

/* Which errors a drain may take as fatal: every fatal code, or (after a calibration call,
 * whose own HD_INVALID_* is harmless) only those that end the servo loop. */
enum { FATAL_ANY, FATAL_LOOP_END };

static int ends_loop(const struct servo *s, HDerror code) {
    for (int i = 0; i < 8 && s->loop_end_codes[i]; i++)
        if (s->loop_end_codes[i] == code) return 1;
    return 0;
}

/* Drain the queue; each error's bits go to its device (or to all, -1 index), a fatal one
 * is remembered. The queue is shared by every device and call: a drain must never drop a
 * fatal error, whoever raised it. */
static void drain_errors(struct servo *s, int64_t tick, uint32_t bits[SERVO_MAX_DEV], int which) {
    for (int n = 0; n < 64; n++) {
        HDErrorInfo e = s->api.get_error();
        if (e.errorCode == HD_SUCCESS) break;
        struct servo_error *r = &s->errors[s->errors_n % SERVO_ERRORS];
        r->code = e.errorCode; r->internal = e.internalErrorCode; r->handle = e.hHD; r->tick = tick;
        __atomic_add_fetch(&s->errors_n, 1, __ATOMIC_RELEASE);
        uint32_t b = fault_bits(s, e.errorCode);
        int hit = 0;
        for (int i = 0; i < s->ndev; i++)
            if (s->dev[i].handle == (int64_t)e.hHD) { bits[i] |= b; hit = 1; }
        if (!hit) for (int i = 0; i < s->ndev; i++) bits[i] |= b;
        int fatal = which == FATAL_ANY ? is_fatal(s, e.errorCode) : ends_loop(s, e.errorCode);
        if (fatal && s->fatal == 0) s->fatal = e.errorCode;
    }
}

/* An eventfd (or a non-blocking pipe where there is none): an eventfd's write takes only a
 * spinlock, so a reader preempted inside its read cannot hold the tick up (a pipe's mutex
 * could: a priority inversion in the kernel). Never blocks. */
static void wake(struct servo *s) {
    if (s->wake_fd >= 0) {
        uint64_t one = 1;
        ssize_t r = write((int)s->wake_fd, &one, sizeof one);
        (void)r;
    }
}

/* ---------------------------------------------------------------------------- a tick */
/* One device's frame. bits: the tick's fault bits per device, from the errors drained so
 * far; a drain here adds to them (for a device ticked earlier they latch at the tick's end). */
static void tick_device(struct servo *s, int idx, int64_t tick, int64_t now, uint32_t bits[SERVO_MAX_DEV],
                        int stopping, double dt_s) {
    struct servo_dev *d = &s->dev[idx];
    const struct hd_api *hd = &s->api;
    HHD h = (HHD)d->handle;
    struct servo_reading r;
    memset(&r, 0, sizeof r);
    hd->make_current(h);
    hd->begin_frame(h);
    int buttons = 0;
    hd->get_doublev(HD_CURRENT_JOINT_ANGLES, r.q_hd);
    hd->get_integerv(HD_CURRENT_BUTTONS, &buttons);
    hd->get_doublev(HD_CURRENT_POSITION, r.position_mm);
    if (d->read_temperature) hd->get_doublev(HD_MOTOR_TEMPERATURE, r.temperature);
    HDenum cal = hd->check_calibration();
    uint64_t noted = 0;
    if (cal != HD_CALIBRATION_OK) {
        noted |= FAULT_CALIBRATION;             /* no torque until calibrated (the stylus in its inkwell) */
        /* never an encoder reset here: it zeroes the encoders wherever the arm is (at start
         * only, omni-bridge --calibrate, with the arm at its reset pose) */
        int64_t style = d->calibration_style & ~(int64_t)HD_CALIBRATION_ENCODER_RESET;
        if (cal == HD_CALIBRATION_NEEDS_UPDATE && style) {
            /* what is queued now is not the update's (this frame's calls, an earlier device's
             * hdEndFrame): into the fatal check first, so that the update's drain cannot lose it */
            drain_errors(s, tick, bits, FATAL_ANY);
            if (!s->fatal) {
                uint32_t own[SERVO_MAX_DEV] = {0};
                hd->update_calibration((HDenum)style);
                /* the update's own errors: recorded; fatal only if they end the servo loop
                 * (a lost link), never for a harmless HD_INVALID_* of the call */
                drain_errors(s, tick, own, FATAL_LOOP_END);
            }
        }
    }
    noted |= bits[idx];
    if (s->fatal) noted |= FAULT_COMM;      /* a condition from the fatal error on: every state says it */
    double tmax = 0.0;
    for (int i = 0; i < 6; i++) if (r.temperature[i] > tmax) tmax = r.temperature[i];
    if (tmax > d->temperature_peak) d->temperature_peak = tmax;
    if (d->read_temperature)
        for (int i = 0; i < 6; i++) {   /* a temperature that never changes guards nothing: the report says so */
            if (r.temperature[i] < d->temperature_min[i]) d->temperature_min[i] = r.temperature[i];
            if (r.temperature[i] > d->temperature_max[i]) d->temperature_max[i] = r.temperature[i];
        }
    if (tmax >= d->warm_fraction) noted |= FAULT_MOTOR_TEMP;    /* before the library's own HD_WARM_MOTORS */
    if (s->force && __atomic_exchange_n(&d->force_reenable, 0, __ATOMIC_SEQ_CST) && !hd->is_enabled(HD_FORCE_OUTPUT)) {
        hd->enable(HD_FORCE_OUTPUT);            /* only on an explicit reset, never on its own */
        __atomic_add_fetch(&d->force_reenables, 1, __ATOMIC_RELEASE);
    }
    if (s->force && !hd->is_enabled(HD_FORCE_OUTPUT)) { noted |= FAULT_FORCE_OFF; d->force_off_ticks++; }
    uint64_t faults = __atomic_or_fetch(&d->faults, noted, __ATOMIC_SEQ_CST);

    struct servo_command c;
    if (read_command(d, &c)) d->last_cmd = c;
    else c = d->last_cmd;           /* a writer preempted mid-write: the command it replaces */
    double wanted[3];
    int64_t flags = servo_choose(&c, now, d->watchdog_ns, faults, d->base_flags, wanted);
    if (flags & FLAG_WATCHDOG) d->watchdog_ticks++;
    if (stopping || s->fatal || !d->torque_allowed) {
        wanted[0] = wanted[1] = wanted[2] = 0.0;
        flags &= ~(int64_t)FLAG_TORQUE_ON;
    }
    if (s->force) {
        double hd_mnm[3];
        if (servo_clamp(d, wanted, dt_s, hd_mnm, r.applied_nm)) { flags |= FLAG_CLAMPED; d->clamped_ticks++; }
        hd->set_doublev(HD_CURRENT_JOINT_TORQUE, hd_mnm);
    }
    hd->end_frame(h);
    if (flags & FLAG_TORQUE_ON) d->torque_on_s += dt_s;
    r.tick = tick;
    r.buttons = (uint32_t)buttons;
    r.calibration = cal;
    r.flags = flags;
    r.faults = (int64_t)faults;
    seq_write(&d->reading, &r, sizeof r);
}

/* The servo thread alone at the real-time priority: set from inside its first tick, so
 * that nothing else inherits it (the bridge's process stays at normal scheduling, and the
 * publisher's and Zenoh's threads with it). On Linux both calls act on the calling thread. */
static void raise_servo_thread(struct servo *s) {
    if (s->rt_cpus) {
        cpu_set_t set;
        CPU_ZERO(&set);
        for (int i = 0; i < 64; i++)
            if ((s->rt_cpus >> i) & 1) CPU_SET(i, &set);
        s->rt_cpus_errno = sched_setaffinity(0, sizeof set, &set) ? errno : 0;
    }
    if (s->rt_priority > 0) {
        struct sched_param p;
        memset(&p, 0, sizeof p);
        p.sched_priority = (int)s->rt_priority;
        s->rt_priority_errno = sched_setscheduler(0, SCHED_FIFO, &p) ? errno : 0;
    }
    __atomic_store_n(&s->servo_tid, (int64_t)syscall(SYS_gettid), __ATOMIC_RELEASE);
}

HDCallbackCode servo_tick(void *user) {
    struct servo *s = (struct servo *)user;
    int64_t t0 = now_ns();
    if (s->start_ns == 0) {
        s->start_ns = t0;
        raise_servo_thread(s);
    }
    int64_t tick = (t0 - s->start_ns + s->servo_period_ns / 2) / s->servo_period_ns;
    int64_t seq = tick / s->ticks_per_state;
    uint32_t bits[SERVO_MAX_DEV] = {0};
    int was_fatal = s->fatal != 0;
    drain_errors(s, tick, bits, FATAL_ANY);
    int stopping = s->zero_ticks_left >= 0;
    /* how long the torque of the last tick was held: the measured interval, not a period */
    int64_t interval = s->last_t0_ns ? t0 - s->last_t0_ns : 0;
    if (interval > s->interval_max_ns) s->interval_max_ns = interval;
    __atomic_store_n(&s->last_t0_ns, t0, __ATOMIC_RELEASE);
    double dt_s = (double)interval * 1e-9;
    for (int i = 0; i < s->ndev; i++) tick_device(s, i, tick, t0, bits, stopping, dt_s);
    /* errors drained after a device's frame (at a later device's calibration update) latch
     * on it now: its next state carries them */
    for (int i = 0; i < s->ndev; i++)
        if (bits[i]) __atomic_or_fetch(&s->dev[i].faults, (uint64_t)bits[i], __ATOMIC_SEQ_CST);
    if (seq > s->last_state_seq) {
        __atomic_store_n(&s->last_state_seq, seq, __ATOMIC_RELEASE);
        s->states++;
        wake(s);
    }
    if (s->fatal && !was_fatal) wake(s);
    if (stopping && s->zero_ticks_left > 0 && --s->zero_ticks_left == 0) wake(s);
    uint64_t dt = (uint64_t)(now_ns() - t0);
    uint64_t us = dt / 1000;
    s->hist[us < SERVO_HIST ? us : SERVO_HIST - 1]++;
    if (dt > s->max_ns) s->max_ns = dt;
    if ((int64_t)dt > s->servo_period_ns) s->overruns++;
    __atomic_add_fetch(&s->callbacks, 1, __ATOMIC_RELEASE);
    return HD_CALLBACK_CONTINUE;
}

/* ------------------------------------------------------------- test entry points only */
/* tests/omni_bridge/test_servo.py: writers and a reader of the command seqlock at full
 * speed, from threads of the test (ctypes runs each call without the GIL). Writer w's
 * k-th command is v = w·n + k: answers_seq v, enable v & 1, torque (v, −v, v/2), so a
 * command copied from two writes is seen. The writers meet at a barrier (*ready counts
 * them in), so that they overlap. */
int64_t servo_test_write_commands(struct servo_dev *d, int64_t writer, int64_t n, int64_t answered_tx_ns,
                                  int64_t *ready, int64_t writers) {
    __atomic_add_fetch(ready, 1, __ATOMIC_ACQ_REL);           /* a barrier: every writer starts at once */
    while (__atomic_load_n(ready, __ATOMIC_ACQUIRE) < writers) {}
    for (int64_t k = 0; k < n; k++) {
        int64_t v = writer * n + k;
        servo_set_command(d, v, answered_tx_ns, v & 1, (double)v, -(double)v, 0.5 * (double)v);
    }
    return n;
}

/* Reads until *stop is nonzero (and once after), as the tick does (1000 tries); out: the
 * reads that got a command, those whose fields came from two writes (torn), and those
 * that gave up. */
void servo_test_read_commands(struct servo_dev *d, const int64_t *stop, int64_t out[3]) {
    out[0] = out[1] = out[2] = 0;
    int last = 0;
    while (!last) {
        last = __atomic_load_n(stop, __ATOMIC_ACQUIRE) != 0;
        struct servo_command c;
        if (!read_command(d, &c)) { out[2]++; continue; }
        if (c.answers_seq < 0) continue;            /* none written yet */
        out[0]++;
        double v = (double)c.answers_seq;
        if (c.enable != (c.answers_seq & 1) || c.torque_nm[0] != v || c.torque_nm[1] != -v || c.torque_nm[2] != 0.5 * v)
            out[1]++;
    }
}

/* Writes readings, as the tick does, until *stop is nonzero: the k-th has tick k and every
 * number of it k, so a reading copied from two writes is seen. Returns the count. */
int64_t servo_test_write_readings(struct servo_dev *d, const int64_t *stop) {
    int64_t k = 0;
    while (!__atomic_load_n(stop, __ATOMIC_ACQUIRE)) {
        struct servo_reading r;
        double v = (double)++k;
        r.version = 0;
        r.tick = r.buttons = r.calibration = r.flags = r.faults = k;
        for (int i = 0; i < 3; i++) r.q_hd[i] = r.position_mm[i] = r.applied_nm[i] = v;
        for (int i = 0; i < SERVO_TEMPS; i++) r.temperature[i] = v;
        seq_write(&d->reading, &r, sizeof r);
        sched_yield();                                  /* a tick writes once a period, not back to back */
    }
    return k;
}
