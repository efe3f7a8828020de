// The Unity face of the iART client: connects to the haptic bridge and the assist server, samples the
// bridge's local state at 30 Hz and sends it to the server as STATE, turns every DECISION into an ASSIST for
// the bridge, maps the therapist's and the patient's keys to the STATE label, and shows the assist state.
// Every decision it makes is in Iart.Client.Core.SessionLogic, which is unit tested outside Unity. The server
// link can be TLS (the Inspector's "Assist server TLS" fields, or ServerTlsOptions from code); the bridge link
// is plaintext on loopback.
using System.IO;
using Iart.Client.Core;
using UnityEngine;

namespace Iart.Client
{
    /// <summary>Session mode as shown in the Inspector (int-backed for Unity serialisation).</summary>
    public enum SessionMode
    {
        Demonstrate = 0,
        Assist = 1,
        Dagger = 2,
    }

    [AddComponentMenu("iART/Assist Behaviour")]
    public sealed class IartAssistBehaviour : MonoBehaviour
    {
        [Header("Assist server")]
        public string serverHost = "127.0.0.1";
        public int serverPort = Protocol.DefaultServerPort;
        [Tooltip("1-64 characters of A-Z a-z 0-9 _ -")]
        public string patient = "p01";
        public SessionMode mode = SessionMode.Demonstrate;
        [Tooltip("Empty: the patient's current model (or the shipped default)")]
        public string model = "";
        [Tooltip("Empty unless the server was started with a token (--token-file or IART_TOKEN)")]
        public string token = "";

        [Header("Assist server TLS")]
        [Tooltip("Connect with TLS 1.2 (the server runs with --tls-cert/--tls-key, and not --tls13-only)")]
        public bool useTls = false;
        [Tooltip("The name the server's certificate must carry (DNS name or IP address). Empty: serverHost")]
        public string tlsServerName = "";
        [Tooltip("The clinic's CA certificate, PEM or DER (import it as .txt or .bytes). Empty and no path: trust the platform's store")]
        public TextAsset tlsCaCertificate;
        [Tooltip("Or the CA certificate as a file (PEM or DER); a relative path is under StreamingAssets")]
        public string tlsCaCertificatePath = "";
        [Tooltip("Mutual TLS (--tls-client-ca): this client's certificate and key, a .pfx / .p12 file; a relative path is under StreamingAssets")]
        public string tlsClientPfxPath = "";
        [Tooltip("Password of the .pfx (stored in the scene: prefer setting it from code)")]
        public string tlsClientPfxPassword = "";

        [Header("Haptic bridge")]
        public string bridgeHost = "127.0.0.1";
        public int bridgePort = Protocol.DefaultBridgePort;
        [Tooltip("Reference curve in the device frame, mm (at least 2 points). Or call SetTrajectory.")]
        public Vector3[] trajectoryMm = new Vector3[0];
        [Tooltip("No-error zone radius r in mm; iART uses 0")]
        public float noErrorRadiusMm = 0f;

        [Header("Keys")]
        [Tooltip("demonstrate: the therapist toggles assistance; assist: the therapist's shadow key")]
        public KeyCode therapistToggleKey = KeyCode.Space;
        [Tooltip("dagger: the patient holds this to force assistance on")]
        public KeyCode patientOverrideOnKey = KeyCode.UpArrow;
        [Tooltip("dagger: the patient holds this to force assistance off")]
        public KeyCode patientOverrideOffKey = KeyCode.DownArrow;

        [Header("Display")]
        public bool showStatus = true;

        IartClient server;
        BridgeClient bridge;
        SessionLogic logic;
        string lastProblem = "";

        /// <summary>The session logic (labels, assist state), or null while disabled.</summary>
        public SessionLogic Logic { get { return logic; } }

        /// <summary>The newest DEVICE_STATE from the bridge, or null.</summary>
        public DeviceStateMsg LatestDeviceState { get { return bridge != null ? bridge.LatestDeviceState : null; } }

        /// <summary>The last server or bridge problem (error, disconnect), for display.</summary>
        public string LastProblem { get { return lastProblem; } }

        /// <summary>TLS settings for the server link set from code (e.g. a password that should not be in the
        /// scene); when set, they replace the Inspector's TLS fields. Takes effect at the next OnEnable.</summary>
        public TlsOptions ServerTlsOptions { get; set; }

        /// <summary>The haptic bridge's secret, set from code (it does not belong in a scene); null sends none,
        /// which is right for a bridge on the loopback without --token-file. Takes effect at the next
        /// OnEnable.</summary>
        public string BridgeToken { get; set; }

        /// <summary>The server client (null while disabled): its TlsProtocol, State, LastFailure.</summary>
        public IartClient Server { get { return server; } }

        /// <summary>The TLS options for the server link from the Inspector fields, or null when useTls is off.</summary>
        public TlsOptions TlsOptionsFromInspector()
        {
            if (!useTls) return null;
            TlsOptions t = new TlsOptions();
            t.ServerName = tlsServerName ?? "";
            if (tlsCaCertificate != null) t.CaCertificates = tlsCaCertificate.bytes;
            t.CaCertificatesPath = ResolvePath(tlsCaCertificatePath);
            t.ClientCertificatePath = ResolvePath(tlsClientPfxPath);
            t.ClientCertificatePassword = tlsClientPfxPassword ?? "";
            return t;
        }

        static string ResolvePath(string p)
        {
            if (string.IsNullOrEmpty(p)) return "";
            return Path.IsPathRooted(p) ? p : Path.Combine(Application.streamingAssetsPath, p);
        }

        void OnEnable()
        {
            logic = new SessionLogic((Mode)(int)mode, 30.0);
            SessionConfig cfg = new SessionConfig();
            cfg.ClientName = "unity:" + Application.productName;
            cfg.Patient = patient;
            cfg.Mode = (Mode)(int)mode;
            cfg.Model = model;
            cfg.Token = token;
            ClientOptions serverOptions = IartClient.DefaultOptions();
            serverOptions.Tls = ServerTlsOptions != null ? ServerTlsOptions : TlsOptionsFromInspector();
            server = new IartClient(serverHost, serverPort, cfg, serverOptions);
            bridge = new BridgeClient(bridgeHost, bridgePort, cfg.ClientName, 0, null);
            bridge.Token = BridgeToken;
            bridge.QueueDeviceStates = false; // the 30 Hz sampler reads LatestDeviceState
            if (trajectoryMm != null && trajectoryMm.Length >= Protocol.MinTrajectoryPoints) SetTrajectory(trajectoryMm);
            bridge.Start();
            server.Start();
        }

        /// <summary>The task's phase: true while tracking the curve, false while returning to the start. The
        /// task sets it; a change is sent to the bridge at once.</summary>
        public bool Tracking
        {
            get { return logic == null || logic.Tracking; }
            set
            {
                if (logic == null) return;
                AssistCommand? cmd = logic.SetTracking(value);
                if (cmd.HasValue) bridge.SendAssist(cmd.Value.On, cmd.Value.Tracking);
            }
        }

        /// <summary>Send a new reference curve (device frame, mm) to the bridge; it is re-sent after a reconnect.</summary>
        public void SetTrajectory(Vector3[] pointsMm)
        {
            Vec3[] p = new Vec3[pointsMm.Length];
            for (int i = 0; i < p.Length; i++) p[i] = new Vec3(pointsMm[i].x, pointsMm[i].y, pointsMm[i].z);
            bridge.SendTrajectory(p, noErrorRadiusMm);
        }

        void Update()
        {
            if (Input.GetKeyDown(therapistToggleKey)) logic.Keys.TherapistToggle();
            logic.Keys.SetOverride(Input.GetKey(patientOverrideOnKey), Input.GetKey(patientOverrideOffKey));

            ClientEvent ev;
            while (server.TryDequeue(out ev))
            {
                switch (ev.Kind)
                {
                    case ClientEventKind.Decision:
                        AssistCommand cmd = logic.OnDecision(ev.Decision);
                        bridge.SendAssist(cmd.On, cmd.Tracking);
                        break;
                    case ClientEventKind.ServerError:
                        lastProblem = ev.Error.Message;
                        Debug.LogWarning(ev.Error.Message);
                        break;
                    case ClientEventKind.Disconnected:
                        AssistCommand off = logic.OnServerLost();
                        bridge.SendAssist(off.On, off.Tracking);
                        lastProblem = ev.Reason;
                        // A TLS failure that is not retried (certificate, name, configuration) needs a person.
                        if (ev.TlsError != null && !ev.WillReconnect) Debug.LogError("iART server: " + ev.Reason);
                        else Debug.LogWarning("iART server: " + ev.Reason);
                        break;
                    case ClientEventKind.Connected:
                        Debug.Log("iART server" + (server.UsesTls ? " (" + server.TlsProtocol + ")" : "") + ": " + ev.Welcome);
                        break;
                }
            }
            while (bridge.TryDequeue(out ev))
            {
                if (ev.Kind == ClientEventKind.ServerError || ev.Kind == ClientEventKind.Disconnected)
                {
                    lastProblem = ev.ToString();
                    Debug.LogWarning("iART bridge: " + ev);
                }
                else if (ev.Kind == ClientEventKind.Connected)
                {
                    Debug.Log("iART bridge: " + ev.BridgeWelcome);
                }
            }

            StateMsg s = logic.Tick(Time.unscaledDeltaTime, Time.realtimeSinceStartupAsDouble, bridge.LatestDeviceState);
            if (s != null) server.SendState(s);
        }

        void OnGUI()
        {
            if (!showStatus || logic == null) return;
            GUI.Label(new Rect(10, 10, 1000, 22), logic.StatusText(server.IsConnected, bridge.IsConnected));
            if (lastProblem.Length > 0) GUI.Label(new Rect(10, 32, 1000, 22), lastProblem);
        }

        void OnDisable()
        {
            if (server != null)
            {
                server.Bye(500); // blocks at most 500 ms for the BYE_ACK
                server.Close();
                server = null;
            }
            if (bridge != null)
            {
                bridge.SendAssist(false, true);
                bridge.Close();
                bridge = null;
            }
        }
    }
}
