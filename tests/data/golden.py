#!/usr/bin/env python3
"""Independent recomputation of the golden numbers asserted in the Rust tests.

Pure Python, no code shared with the crate: forward Euler of eq 10 (the paper's eq 12 with its
typos fixed), and RK4 with 40 sub-steps per sample under a zero-order hold for the `exact`
integrator (instead of the crate's matrix exponential). S is sampled max(k_T i − T_L).

Run: python3 tests/data/golden.py [all|eol|whatif|exact|none]   (`all` takes a few minutes)
Output of `all` (2026-12-15): Euler S0 0.997410, EOLs 682/622/364, thresholds k_T 0.884645,
T_L 0.389167, S now 0.926307, HI 0.1598/0.0781, what-if frozen 527/682, restart 404/430,
restart of T_L at 200: 481, exact S0 0.942315, EOLs 722/618/370; reaction wheel 14.0046 mN·m,
b = 3.87440e-5.
"""
import math, sys
R,L,J,B,K,TL = 11.2,0.1215,0.022145,0.002953,1.28,0.05
dt, dur, V, on = 0.005, 3.0, 10.0, 1.5
N = int(round(dur/dt))  # samples
def volts(s): return V if s*dt < on - 1e-12 else 0.0
def f(x, v, k, tl, b, r=R, l=L, j=J):
    w,i = x
    return ((k*i - tl - b*w)/j, (v - r*i - k*w)/l)
def step_euler(x, v, k, tl, b):
    d = f(x, v, k, tl, b); return (x[0]+dt*d[0], x[1]+dt*d[1])
def step_exact(x, v, k, tl, b, sub=40):
    h = dt/sub
    for _ in range(sub):
        k1=f(x,v,k,tl,b); x2=(x[0]+h/2*k1[0],x[1]+h/2*k1[1])
        k2=f(x2,v,k,tl,b); x3=(x[0]+h/2*k2[0],x[1]+h/2*k2[1])
        k3=f(x3,v,k,tl,b); x4=(x[0]+h*k3[0],x[1]+h*k3[1])
        k4=f(x4,v,k,tl,b)
        x=(x[0]+h/6*(k1[0]+2*k2[0]+2*k3[0]+k4[0]), x[1]+h/6*(k1[1]+2*k2[1]+2*k3[1]+k4[1]))
    return x
def S(k, tl, b=B, exact=False):
    x=(0.0,0.0); best=-1e300
    st = step_exact if exact else step_euler
    for s in range(N):
        best=max(best, k*x[1]-tl)
        x=st(x, volts(s), k, tl, b)
    return best
def kt_at(t, onset=0.0): return K - 5.7974e-4*max(0.0, t-onset)
def tl_at(t, rate, onset=0.0): return TL*math.exp(rate*max(0.0, t-onset))
def eol(kf, tf, start=0, exact=False, thr=None):
    # S is monotone decreasing in t for these scenarios: binary search for the first failing cycle.
    lo, hi = start, start+1
    while S(kf(hi), tf(hi), exact=exact) >= thr: lo, hi = hi, start + 2*(hi-start)
    if S(kf(lo), tf(lo), exact=exact) < thr: return lo
    while hi-lo>1:
        m=(lo+hi)//2
        if S(kf(m), tf(m), exact=exact) < thr: hi=m
        else: lo=m
    return hi
def bisect(g, lo, hi):
    for _ in range(80):
        m=0.5*(lo+hi)
        if g(m): hi=m
        else: lo=m
    return 0.5*(lo+hi)
what = sys.argv[1] if len(sys.argv)>1 else "all"
s0=S(K,TL); thr=0.7*s0
print("Euler S0", s0, "thr", thr)
if what in ("all","eol"):
    print("Euler EOL case1", eol(lambda t: kt_at(t), lambda t: TL, thr=thr))
    print("Euler EOL case2", eol(lambda t: K, lambda t: tl_at(t,3.3e-3), thr=thr))
    print("Euler EOL case3", eol(lambda t: kt_at(t), lambda t: tl_at(t,3.9e-3), thr=thr))
kth = bisect(lambda k: S(k,TL) >= thr, 0.5, K); tlh = bisect(lambda tl: S(K,tl) < thr, TL, 1.0)
print("thresholds k_T", kth, "T_L", tlh)
print("S now (truth at 109)", S(kt_at(109), tl_at(109,3.9e-3)))
print("HI k_T", (K-kt_at(109))/(K-kth), "HI T_L", (TL-tl_at(109,3.9e-3))/(TL-tlh))
if what in ("all","whatif"):
    print("what-if frozen k_T replaced", eol(lambda t: K, lambda t: tl_at(t,3.9e-3), start=109, thr=thr))
    print("what-if frozen T_L replaced", eol(lambda t: kt_at(t), lambda t: TL, start=109, thr=thr))
    print("what-if restart k_T at 109", eol(lambda t: kt_at(t,109), lambda t: tl_at(t,3.9e-3), start=109, thr=thr))
    print("what-if restart T_L at 109", eol(lambda t: kt_at(t), lambda t: tl_at(t,3.9e-3,109), start=109, thr=thr))
    print("what-if restart T_L at 200", eol(lambda t: kt_at(t) if t<200 else kt_at(t), lambda t: tl_at(t,3.9e-3) if t<200 else tl_at(t,3.9e-3,200), start=109, thr=thr))
if what in ("all","exact"):
    e0=S(K,TL,exact=True); print("exact S0", e0)
    et=0.7*e0
    print("exact EOL case1", eol(lambda t: kt_at(t), lambda t: TL, exact=True, thr=et))
    print("exact EOL case2", eol(lambda t: K, lambda t: tl_at(t,3.3e-3), exact=True, thr=et))
    print("exact EOL case3", eol(lambda t: kt_at(t), lambda t: tl_at(t,3.9e-3), exact=True, thr=et))


def reaction_wheel():
    """Table 3: J dω/dt = k i − T_L − b ω at ω* = 314.16 rad/s, 24 V pull-up, Euler at 1 ms."""
    R,L,J,K,TL=22.0,0.1215,0.001143,0.054,0.0001
    dt=0.001; N=30000; V=24.0; ws=314.16
    def tq(b):
        w=i=0.0
        for s in range(N):
            nw=w+dt*(K*i-TL-b*w)/J; ni=i+dt*(V-R*i-K*w)/L
            if w<=ws<=nw and nw>w:
                f=(ws-w)/(nw-w); t0=K*i-TL-b*w; t1=K*ni-TL-b*nw; return t0+f*(t1-t0)
            w,i=nw,ni
        return 0.0
    print("healthy torque at w*", tq(1.01e-5))
    lo,hi=1.01e-5,1e-3
    for _ in range(60):
        m=0.5*(lo+hi)
        if tq(m)<0.005: hi=m
        else: lo=m
    print("b at 5 mN m", 0.5*(lo+hi))

reaction_wheel()
