/* bodies.c: the state of many PyBullet bodies read, and their wrenches applied, in one call
 * from Python each (physics/bodies.py owns the why and the checks).
 *
 * It calls Bullet's client C API, the functions the pybullet module itself is built on and
 * exports, through the pointers in an Api table filled from Python: the same requests, in the
 * same order, as PyBullet's getBasePositionAndOrientation, getBaseVelocity,
 * applyExternalForce and applyExternalTorque make, without the Python objects around them.
 * Called with the GIL held (ctypes.PyDLL), as PyBullet's own functions are, so no other
 * thread of the process can talk to the client meanwhile. */

typedef void *Handle;

typedef struct {
    Handle (*state_request)(Handle client, int body);
    Handle (*submit)(Handle client, Handle command);
    int (*actual_state)(Handle status, int *body, int *dof_q, int *dof_u, const double **frame,
                        const double **q, const double **u, const double **reactions);
    Handle (*force_command)(Handle client);
    void (*add_force)(Handle command, int body, int link, const double *force,
                      const double *position, int flags);
    void (*add_torque)(Handle command, int body, int link, const double *torque, int flags);
} Api;

/* Both calls take the client's slot in pybullet's table of clients with the handle: a client
 * disconnected since (its slot emptied, the handle freed) is refused, as PyBullet's own calls
 * refuse it, before anything is submitted to it. */

/* Each body's base state into out (n, STATE_SIZE, given by bodies.py): position, quaternion
 * xyzw, linear velocity, angular velocity, world frame: one actual-state request per body
 * (PyBullet makes one for the pose and another for the velocity). Returns -1; -2 if the client
 * is no longer connected; or the index of the first body whose request failed (out is then
 * incomplete). */
long read_states(const Api *api, Handle const *slot, Handle client, const int *bodies, long n,
                 double *out)
{
    if (*slot != client)
        return -2;
    for (long k = 0; k < n; ++k) {
        Handle status = api->submit(client, api->state_request(client, bodies[k]));
        int body, dof_q, dof_u;
        const double *frame, *q, *u, *reactions;
        if (!api->actual_state(status, &body, &dof_q, &dof_u, &frame, &q, &u, &reactions)
            || dof_q < 7 || dof_u < 6)
            return k;
        double *row = out + STATE_SIZE * k;
        for (int j = 0; j < 7; ++j)
            row[j] = q[j];
        for (int j = 0; j < 6; ++j)
            row[7 + j] = u[j];
    }
    return -1;
}

/* Each body's force (n, 3) at its base origin and torque (n, 3), both in the frame ``flags``
 * names: one command each, force first. One command carries one entry: the client library
 * of pybullet 3.2.x stores the k-th vector of a command from slot k rather than 3k, so
 * several entries in one command would reach the server overlapped (measured: wrong
 * trajectories). Returns 0, or -2 if the client is no longer connected. */
int apply_wrenches(const Api *api, Handle const *slot, Handle client, const int *bodies, long n,
                   const double *forces, const double *torques, int flags)
{
    static const double origin[3] = {0.0, 0.0, 0.0};
    if (*slot != client)
        return -2;
    for (long k = 0; k < n; ++k) {
        Handle command = api->force_command(client);
        api->add_force(command, bodies[k], -1, forces + 3 * k, origin, flags);
        api->submit(client, command);
        command = api->force_command(client);
        api->add_torque(command, bodies[k], -1, torques + 3 * k, flags);
        api->submit(client, command);
    }
    return 0;
}
