"""Compiled kernels of Madgwick's and Mahony's filters, as published.

The update equations and their operation order follow S. Madgwick's reference C
implementation (``MadgwickAHRS.c`` / ``MahonyAHRS.c``, 2011-2012), in float64:
Madgwick, "An efficient orientation filter for inertial and inertial/magnetic
sensor arrays", 2010; Mahony, Hamel, Pflimlin, "Nonlinear complementary filters
on the special orthogonal group", IEEE TAC 53(5), 2008. Both work in their own
earth frame (x toward magnetic North, z up: North-West-Up); the public classes
turn it into ENU.

State arrays (float64, updated in place): Madgwick ``[q0, q1, q2, q3]``;
Mahony ``[q0, q1, q2, q3, ifx, ify, ifz]`` (``if*`` = the integral feedback,
2·Ki·∫e dt, rad/s). A sample whose gyro has a NaN is a dropout and leaves the
state unchanged; an accelerometer sample that is all zero or has a NaN gives no
correction (gyro only); a magnetometer sample that is all zero or has a NaN
falls back to the IMU (6D) update, as in the reference code.

``*_step`` is the one-sample update; ``*_batch`` loops it, so a batch run and a
step-by-step run are equal bit for bit.
"""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True, inline="always")
def nan3(x, y, z):
    """True if any of the three components is NaN (a dropout)."""
    return (x != x) or (y != y) or (z != z)


@njit(cache=True, inline="always")
def _bad3(x, y, z):
    return nan3(x, y, z) or (x == 0.0 and y == 0.0 and z == 0.0)


@njit(cache=True, inline="always")
def _unit3(x, y, z):
    r = 1.0 / math.sqrt(x * x + y * y + z * z)
    return x * r, y * r, z * r


@njit(cache=True, inline="always")
def _products(q0, q1, q2, q3):
    """The ten products q_i q_j (i <= j) of the reference code, in its order."""
    return (q0 * q0, q0 * q1, q0 * q2, q0 * q3, q1 * q1, q1 * q2, q1 * q3, q2 * q2, q2 * q3,
            q3 * q3)


@njit(cache=True, inline="always")
def _store_unit4(s, q0, q1, q2, q3):
    """``s[0:4]`` = (q0, q1, q2, q3) normalised (as the reference code: times 1/√n²)."""
    r = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    s[0] = q0 * r
    s[1] = q1 * r
    s[2] = q2 * r
    s[3] = q3 * r


@njit(cache=True, inline="always")
def madgwick_step(s, beta, dt, gx, gy, gz, ax, ay, az, mx, my, mz):
    if nan3(gx, gy, gz):
        return
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    qDot1 = 0.5 * (-q1 * gx - q2 * gy - q3 * gz)
    qDot2 = 0.5 * (q0 * gx + q2 * gz - q3 * gy)
    qDot3 = 0.5 * (q0 * gy - q1 * gz + q3 * gx)
    qDot4 = 0.5 * (q0 * gz + q1 * gy - q2 * gx)
    if not _bad3(ax, ay, az):
        ax, ay, az = _unit3(ax, ay, az)
        if not _bad3(mx, my, mz):
            mx, my, mz = _unit3(mx, my, mz)
            _2q0mx = 2.0 * q0 * mx
            _2q0my = 2.0 * q0 * my
            _2q0mz = 2.0 * q0 * mz
            _2q1mx = 2.0 * q1 * mx
            _2q0 = 2.0 * q0
            _2q1 = 2.0 * q1
            _2q2 = 2.0 * q2
            _2q3 = 2.0 * q3
            _2q0q2 = 2.0 * q0 * q2
            _2q2q3 = 2.0 * q2 * q3
            q0q0, q0q1, q0q2, q0q3, q1q1, q1q2, q1q3, q2q2, q2q3, q3q3 = _products(q0, q1, q2, q3)
            hx = (mx * q0q0 - _2q0my * q3 + _2q0mz * q2 + mx * q1q1 + _2q1 * my * q2
                  + _2q1 * mz * q3 - mx * q2q2 - mx * q3q3)
            hy = (_2q0mx * q3 + my * q0q0 - _2q0mz * q1 + _2q1mx * q2 - my * q1q1
                  + my * q2q2 + _2q2 * mz * q3 - my * q3q3)
            _2bx = math.sqrt(hx * hx + hy * hy)
            _2bz = (-_2q0mx * q2 + _2q0my * q1 + mz * q0q0 + _2q1mx * q3 - mz * q1q1
                    + _2q2 * my * q3 - mz * q2q2 + mz * q3q3)
            _4bx = 2.0 * _2bx
            _4bz = 2.0 * _2bz
            fx = _2bx * (0.5 - q2q2 - q3q3) + _2bz * (q1q3 - q0q2) - mx
            fy = _2bx * (q1q2 - q0q3) + _2bz * (q0q1 + q2q3) - my
            fz = _2bx * (q0q2 + q1q3) + _2bz * (0.5 - q1q1 - q2q2) - mz
            e1 = 2.0 * q1q3 - _2q0q2 - ax
            e2 = 2.0 * q0q1 + _2q2q3 - ay
            e3 = 1 - 2.0 * q1q1 - 2.0 * q2q2 - az
            s0 = (-_2q2 * e1 + _2q1 * e2 - _2bz * q2 * fx + (-_2bx * q3 + _2bz * q1) * fy
                  + _2bx * q2 * fz)
            s1 = (_2q3 * e1 + _2q0 * e2 - 4.0 * q1 * e3 + _2bz * q3 * fx
                  + (_2bx * q2 + _2bz * q0) * fy + (_2bx * q3 - _4bz * q1) * fz)
            s2 = (-_2q0 * e1 + _2q3 * e2 - 4.0 * q2 * e3 + (-_4bx * q2 - _2bz * q0) * fx
                  + (_2bx * q1 + _2bz * q3) * fy + (_2bx * q0 - _4bz * q2) * fz)
            s3 = (_2q1 * e1 + _2q2 * e2 + (-_4bx * q3 + _2bz * q1) * fx
                  + (-_2bx * q0 + _2bz * q2) * fy + _2bx * q1 * fz)
        else:
            _2q0 = 2.0 * q0
            _2q1 = 2.0 * q1
            _2q2 = 2.0 * q2
            _2q3 = 2.0 * q3
            _4q0 = 4.0 * q0
            _4q1 = 4.0 * q1
            _4q2 = 4.0 * q2
            _8q1 = 8.0 * q1
            _8q2 = 8.0 * q2
            q0q0 = q0 * q0
            q1q1 = q1 * q1
            q2q2 = q2 * q2
            q3q3 = q3 * q3
            s0 = _4q0 * q2q2 + _2q2 * ax + _4q0 * q1q1 - _2q1 * ay
            s1 = (_4q1 * q3q3 - _2q3 * ax + 4.0 * q0q0 * q1 - _2q0 * ay - _4q1
                  + _8q1 * q1q1 + _8q1 * q2q2 + _4q1 * az)
            s2 = (4.0 * q0q0 * q2 + _2q0 * ax + _4q2 * q3q3 - _2q3 * ay - _4q2
                  + _8q2 * q1q1 + _8q2 * q2q2 + _4q2 * az)
            s3 = 4.0 * q1q1 * q3 - _2q1 * ax + 4.0 * q2q2 * q3 - _2q2 * ay
        n2 = s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3
        if n2 > 0.0:
            r = 1.0 / math.sqrt(n2)
            qDot1 -= beta * (s0 * r)
            qDot2 -= beta * (s1 * r)
            qDot3 -= beta * (s2 * r)
            qDot4 -= beta * (s3 * r)
    q0 += qDot1 * dt
    q1 += qDot2 * dt
    q2 += qDot3 * dt
    q3 += qDot4 * dt
    _store_unit4(s, q0, q1, q2, q3)


@njit(cache=True, inline="always")
def mahony_step(s, two_kp, two_ki, dt, gx, gy, gz, ax, ay, az, mx, my, mz):
    if nan3(gx, gy, gz):
        return
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    if not _bad3(ax, ay, az):
        ax, ay, az = _unit3(ax, ay, az)
        if not _bad3(mx, my, mz):
            mx, my, mz = _unit3(mx, my, mz)
            q0q0, q0q1, q0q2, q0q3, q1q1, q1q2, q1q3, q2q2, q2q3, q3q3 = _products(q0, q1, q2, q3)
            hx = 2.0 * (mx * (0.5 - q2q2 - q3q3) + my * (q1q2 - q0q3) + mz * (q1q3 + q0q2))
            hy = 2.0 * (mx * (q1q2 + q0q3) + my * (0.5 - q1q1 - q3q3) + mz * (q2q3 - q0q1))
            bx = math.sqrt(hx * hx + hy * hy)
            bz = 2.0 * (mx * (q1q3 - q0q2) + my * (q2q3 + q0q1) + mz * (0.5 - q1q1 - q2q2))
            halfvx = q1q3 - q0q2
            halfvy = q0q1 + q2q3
            halfvz = q0q0 - 0.5 + q3q3
            halfwx = bx * (0.5 - q2q2 - q3q3) + bz * (q1q3 - q0q2)
            halfwy = bx * (q1q2 - q0q3) + bz * (q0q1 + q2q3)
            halfwz = bx * (q0q2 + q1q3) + bz * (0.5 - q1q1 - q2q2)
            halfex = (ay * halfvz - az * halfvy) + (my * halfwz - mz * halfwy)
            halfey = (az * halfvx - ax * halfvz) + (mz * halfwx - mx * halfwz)
            halfez = (ax * halfvy - ay * halfvx) + (mx * halfwy - my * halfwx)
        else:
            halfvx = q1 * q3 - q0 * q2
            halfvy = q0 * q1 + q2 * q3
            halfvz = q0 * q0 - 0.5 + q3 * q3
            halfex = ay * halfvz - az * halfvy
            halfey = az * halfvx - ax * halfvz
            halfez = ax * halfvy - ay * halfvx
        if two_ki > 0.0:
            s[4] += two_ki * halfex * dt
            s[5] += two_ki * halfey * dt
            s[6] += two_ki * halfez * dt
            gx += s[4]
            gy += s[5]
            gz += s[6]
        else:
            s[4] = 0.0
            s[5] = 0.0
            s[6] = 0.0
        gx += two_kp * halfex
        gy += two_kp * halfey
        gz += two_kp * halfez
    gx *= 0.5 * dt
    gy *= 0.5 * dt
    gz *= 0.5 * dt
    qa, qb, qc = q0, q1, q2
    q0 += -qb * gx - qc * gy - q3 * gz
    q1 += qa * gx + qc * gz - q3 * gy
    q2 += qa * gy - qb * gz + q3 * gx
    q3 += qa * gz + qb * gy - qc * gx
    _store_unit4(s, q0, q1, q2, q3)


_H = math.sqrt(0.5)  # q_enu_from_nwu = rotation by +90° about z


@njit(cache=True, inline="always")
def q_enu(s):
    """The state's ``s[0:4]`` (q_nwu_from_sensor) as q_enu_from_sensor, wxyz:
    [c, 0, 0, c] ⊗ q_nwu."""
    q0, q1, q2, q3 = s[0], s[1], s[2], s[3]
    return _H * (q0 - q3), _H * (q1 - q2), _H * (q2 + q1), _H * (q3 + q0)


@njit(cache=True, inline="always")
def _out_enu(s, out, i):
    out[i, 0], out[i, 1], out[i, 2], out[i, 3] = q_enu(s)


@njit(cache=True)
def madgwick_batch(s, beta, dt, gyr, acc, mag, use_mag, out):
    for i in range(gyr.shape[0]):
        if use_mag:
            madgwick_step(s, beta, dt, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1],
                          acc[i, 2], mag[i, 0], mag[i, 1], mag[i, 2])
        else:
            madgwick_step(s, beta, dt, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0], acc[i, 1],
                          acc[i, 2], 0.0, 0.0, 0.0)
        _out_enu(s, out, i)


@njit(cache=True)
def mahony_batch(s, two_kp, two_ki, dt, gyr, acc, mag, use_mag, out):
    for i in range(gyr.shape[0]):
        if use_mag:
            mahony_step(s, two_kp, two_ki, dt, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0],
                        acc[i, 1], acc[i, 2], mag[i, 0], mag[i, 1], mag[i, 2])
        else:
            mahony_step(s, two_kp, two_ki, dt, gyr[i, 0], gyr[i, 1], gyr[i, 2], acc[i, 0],
                        acc[i, 1], acc[i, 2], 0.0, 0.0, 0.0)
        _out_enu(s, out, i)


