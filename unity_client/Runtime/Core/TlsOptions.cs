// TLS settings of a client connection (the assist server's `--tls-cert`): which name to check, which CA to
// trust (the platform's store or the clinic's own CA), an optional client certificate for mutual TLS, and the
// protocol versions to offer. Plus the certificate loading helpers they need (PEM / DER / PKCS#12), written
// against .NET Standard 2.0 (no X509Certificate2.CreateFromPem, which is .NET 5+).
using System;
using System.Collections.Generic;
using System.IO;
using System.Security.Authentication;
using System.Security.Cryptography;
using System.Security.Cryptography.X509Certificates;
using System.Text;

namespace Iart.Client.Core
{
    /// <summary>TLS for a client connection. Set <see cref="ClientOptions.Tls"/> to an instance to turn TLS
    /// on (null, the default, is plaintext).</summary>
    /// <remarks>
    /// Trust: with no CA given (<see cref="CaCertificates"/> and <see cref="CaCertificatesPath"/> both empty) the
    /// server's certificate must be trusted by the platform's store. With a CA, the certificate must chain to
    /// exactly one of the given CA certificates (the platform's store is not consulted). In both cases the
    /// certificate must be valid now, be usable for a TLS server (extended key usage), and carry the server
    /// name (<see cref="ServerName"/>, default the host) in its subjectAltName (DNS name or IP address; the
    /// subject CN is not looked at, as with rustls). Validation is never turned off. Revocation is not checked
    /// (clinic CAs rarely publish a reachable CRL or OCSP responder).
    /// <para>The files are read at the first connect attempt; a missing file, a wrong password or a client
    /// certificate without its private key stops the client with an <see cref="IartTlsException"/> of kind
    /// <see cref="TlsFailure.Configuration"/>.</para>
    /// </remarks>
    public sealed class TlsOptions
    {
        /// <summary>The name the server's certificate must carry (DNS name or IP address). Empty: the host the
        /// client connects to. Also sent as SNI.</summary>
        public string ServerName = "";
        /// <summary>The CA certificate(s) to trust instead of the platform's store: PEM (one or more
        /// <c>BEGIN CERTIFICATE</c> blocks) or DER bytes. Null: see <see cref="CaCertificatesPath"/>.</summary>
        public byte[] CaCertificates;
        /// <summary>A file with the CA certificate(s) to trust (PEM or DER). Empty: see
        /// <see cref="CaCertificates"/>; both empty: the platform's store.</summary>
        public string CaCertificatesPath = "";
        /// <summary>The client certificate for mutual TLS (with its private key). Null: see
        /// <see cref="ClientCertificatePath"/>.</summary>
        public X509Certificate2 ClientCertificate;
        /// <summary>A PKCS#12 file (.pfx / .p12) with the client certificate and its private key, for mutual
        /// TLS. Empty and <see cref="ClientCertificate"/> null: no client certificate.</summary>
        public string ClientCertificatePath = "";
        /// <summary>The password of <see cref="ClientCertificatePath"/>.</summary>
        public string ClientCertificatePassword = "";
        /// <summary>The protocol versions to offer. TLS 1.2: Unity's and Mono's TLS stacks speak 1.2 at most and
        /// <c>SslProtocols.Tls13</c> is not in .NET Standard 2.0. On a runtime that speaks 1.3, add it with
        /// <c>(SslProtocols)12288</c>.</summary>
        public SslProtocols Protocols = SslProtocols.Tls12;

        /// <summary>TLS trusting the platform's certificate store.</summary>
        public TlsOptions()
        {
        }

        /// <summary>TLS trusting only the CA certificate(s) in a file (PEM or DER).</summary>
        public static TlsOptions TrustingCaFile(string caPath)
        {
            TlsOptions o = new TlsOptions();
            o.CaCertificatesPath = caPath;
            return o;
        }

        /// <summary>TLS trusting only the given CA certificate(s) (PEM or DER bytes).</summary>
        public static TlsOptions TrustingCa(byte[] caPemOrDer)
        {
            TlsOptions o = new TlsOptions();
            o.CaCertificates = caPemOrDer;
            return o;
        }

        /// <summary>True when no CA is given: the platform's store decides.</summary>
        public bool UsesPlatformTrust
        {
            get { return CaCertificates == null && string.IsNullOrEmpty(CaCertificatesPath); }
        }

        public TlsOptions Clone()
        {
            TlsOptions o = (TlsOptions)MemberwiseClone();
            if (CaCertificates != null) o.CaCertificates = (byte[])CaCertificates.Clone();
            return o;
        }

        // ---- certificate loading ----

        const string PemBegin = "-----BEGIN CERTIFICATE-----";
        const string PemEnd = "-----END CERTIFICATE-----";

        /// <summary>Every certificate in PEM text (one or more <c>BEGIN CERTIFICATE</c> blocks) or in DER bytes.</summary>
        /// <exception cref="ArgumentException">no certificate in the bytes.</exception>
        /// <exception cref="CryptographicException">a block that is not a certificate.</exception>
        public static X509Certificate2Collection LoadCertificates(byte[] pemOrDer)
        {
            if (pemOrDer == null || pemOrDer.Length == 0) throw new ArgumentException("no certificate: the data is empty");
            X509Certificate2Collection certs = new X509Certificate2Collection();
            string text = Encoding.ASCII.GetString(pemOrDer);
            int at = text.IndexOf(PemBegin, StringComparison.Ordinal);
            if (at < 0)
            {
                if (pemOrDer[0] != 0x30)
                    throw new ArgumentException("neither a PEM certificate (no \"" + PemBegin + "\" line) nor DER");
                certs.Add(new X509Certificate2(pemOrDer));
                return certs;
            }
            while (at >= 0)
            {
                int start = at + PemBegin.Length;
                int end = text.IndexOf(PemEnd, start, StringComparison.Ordinal);
                if (end < 0) throw new ArgumentException("a PEM certificate block without its \"" + PemEnd + "\" line");
                StringBuilder b64 = new StringBuilder();
                for (int i = start; i < end; i++)
                    if (!char.IsWhiteSpace(text[i])) b64.Append(text[i]);
                byte[] der;
                try { der = Convert.FromBase64String(b64.ToString()); }
                catch (FormatException e) { throw new ArgumentException("a PEM certificate block that is not base64: " + e.Message); }
                certs.Add(new X509Certificate2(der));
                at = text.IndexOf(PemBegin, end + PemEnd.Length, StringComparison.Ordinal);
            }
            return certs;
        }

        /// <summary>Every certificate in a PEM or DER file.</summary>
        public static X509Certificate2Collection LoadCertificates(string path)
        {
            return LoadCertificates(File.ReadAllBytes(path));
        }

        /// <summary>A client certificate with its private key from a PKCS#12 file (.pfx / .p12).</summary>
        /// <remarks>Mono (and so Unity) reads PKCS#12 encrypted with 3DES / RC2 and a SHA-1 MAC, not the AES
        /// that OpenSSL 3 uses by default: export with <c>openssl pkcs12 -export -keypbe PBE-SHA1-3DES -certpbe
        /// PBE-SHA1-3DES -macalg sha1</c> (or <c>-legacy</c>).</remarks>
        public static X509Certificate2 LoadPkcs12(string path, string password)
        {
            return new X509Certificate2(File.ReadAllBytes(path), password ?? "");
        }

        /// <summary>A client certificate with its private key from PKCS#12 bytes (e.g. a TextAsset's bytes).</summary>
        public static X509Certificate2 LoadPkcs12(byte[] pfx, string password)
        {
            return new X509Certificate2(pfx, password ?? "");
        }
    }

    /// <summary>The loaded form of a <see cref="TlsOptions"/>: the trusted CAs (null = the platform's store)
    /// and the client certificate (or null).</summary>
    internal sealed class TlsMaterial
    {
        public X509Certificate2Collection TrustedCas;
        public X509Certificate2 ClientCertificate;

        /// <summary>Reads the files; every failure is an <see cref="IartTlsException"/> of kind
        /// <see cref="TlsFailure.Configuration"/> naming the file.</summary>
        public static TlsMaterial Load(TlsOptions o, string where)
        {
            TlsMaterial m = new TlsMaterial();
            if (!o.UsesPlatformTrust)
            {
                X509Certificate2Collection cas = new X509Certificate2Collection();
                if (o.CaCertificates != null) cas.AddRange(LoadCas(o.CaCertificates, "TlsOptions.CaCertificates", where));
                if (!string.IsNullOrEmpty(o.CaCertificatesPath))
                {
                    byte[] bytes;
                    try { bytes = File.ReadAllBytes(o.CaCertificatesPath); }
                    catch (Exception e)
                    {
                        throw Config(where, "cannot read the CA certificate file " + o.CaCertificatesPath + ": " + e.Message, e);
                    }
                    cas.AddRange(LoadCas(bytes, o.CaCertificatesPath, where));
                }
                m.TrustedCas = cas;
            }
            if (o.ClientCertificate != null && !string.IsNullOrEmpty(o.ClientCertificatePath))
                throw Config(where, "both TlsOptions.ClientCertificate and ClientCertificatePath are set; give one", null);
            if (!string.IsNullOrEmpty(o.ClientCertificatePath))
            {
                byte[] pfx;
                try { pfx = File.ReadAllBytes(o.ClientCertificatePath); }
                catch (Exception e)
                {
                    throw Config(where, "cannot read the client certificate file " + o.ClientCertificatePath + ": " + e.Message, e);
                }
                try { m.ClientCertificate = TlsOptions.LoadPkcs12(pfx, o.ClientCertificatePassword); }
                catch (Exception e)
                {
                    throw Config(where, "cannot open the client certificate " + o.ClientCertificatePath + " (" + e.Message +
                        "): a wrong password, not a PKCS#12 file, or one encrypted with AES (OpenSSL 3's default), which " +
                        "Mono/Unity cannot read: re-export it with `openssl pkcs12 -export -keypbe PBE-SHA1-3DES -certpbe " +
                        "PBE-SHA1-3DES -macalg sha1`", e);
                }
            }
            else
            {
                m.ClientCertificate = o.ClientCertificate;
            }
            if (m.ClientCertificate != null && !m.ClientCertificate.HasPrivateKey)
                throw Config(where, "the client certificate " + m.ClientCertificate.Subject + " has no private key (give a " +
                    ".pfx / .p12 with the key, not a .cer / .pem certificate alone)", null);
            return m;
        }

        static X509Certificate2Collection LoadCas(byte[] bytes, string what, string where)
        {
            try
            {
                X509Certificate2Collection c = TlsOptions.LoadCertificates(bytes);
                if (c.Count == 0) throw new ArgumentException("no certificate");
                return c;
            }
            catch (Exception e)
            {
                throw Config(where, "the CA certificate " + what + " is not usable: " + e.Message, e);
            }
        }

        static IartTlsException Config(string where, string why, Exception inner)
        {
            return new IartTlsException(TlsFailure.Configuration, "TLS configuration for " + where + ": " + why,
                inner != null ? inner.Message : null, inner);
        }
    }

    /// <summary>Certificate checks done by the client itself, the same on every runtime: the chain to a given
    /// CA, the server name against subjectAltName, the extended key usage.</summary>
    public static class TlsValidation
    {
        static readonly HashSet<X509ChainStatusFlags> Tolerated = new HashSet<X509ChainStatusFlags>
        {
            X509ChainStatusFlags.NoError,
            // Our CA is not in the platform's store: expected, and why it is compared below.
            X509ChainStatusFlags.UntrustedRoot,
            // The given CA is not self-signed (an intermediate used as the trust anchor).
            X509ChainStatusFlags.PartialChain,
        };

        /// <summary>True when <paramref name="leaf"/> chains to exactly one of <paramref name="cas"/> (the
        /// chain's last element is byte-for-byte one of them), every signature checks and every certificate is
        /// valid now. <paramref name="presented"/> (may be null) supplies the intermediates the peer sent.</summary>
        public static bool ChainsTo(X509Certificate2 leaf, X509Chain presented, X509Certificate2Collection cas, out string why)
        {
            X509Chain chain = new X509Chain();
            chain.ChainPolicy.RevocationMode = X509RevocationMode.NoCheck;
            chain.ChainPolicy.VerificationFlags = X509VerificationFlags.AllowUnknownCertificateAuthority;
            chain.ChainPolicy.VerificationTime = DateTime.Now;
            foreach (X509Certificate2 ca in cas) chain.ChainPolicy.ExtraStore.Add(ca);
            if (presented != null)
                for (int i = 1; i < presented.ChainElements.Count; i++)
                    chain.ChainPolicy.ExtraStore.Add(presented.ChainElements[i].Certificate);
            bool built = chain.Build(leaf);
            X509ChainElementCollection els = chain.ChainElements;
            if (els.Count == 0)
            {
                why = "no certificate chain could be built for " + Describe(leaf) + StatusText(chain.ChainStatus);
                return false;
            }
            X509Certificate2 root = els[els.Count - 1].Certificate;
            X509Certificate2 anchor = null;
            foreach (X509Certificate2 ca in cas)
                if (SameBytes(ca.RawData, root.RawData)) anchor = ca;
            if (anchor == null)
            {
                why = "the server's certificate " + Describe(leaf) + " does not chain to the trusted CA (" + Subjects(cas) +
                      "); its chain ends at " + root.Subject;
                return false;
            }
            List<string> problems = new List<string>();
            foreach (X509ChainElement el in els)
                foreach (X509ChainStatus st in el.ChainElementStatus)
                    if (!Tolerated.Contains(st.Status))
                        problems.Add(el.Certificate.Subject + ": " + st.Status + Info(st));
            if (problems.Count > 0)
            {
                why = "the server's certificate " + Describe(leaf) + " chains to " + anchor.Subject + " but is not valid: " +
                      string.Join("; ", problems.ToArray());
                return false;
            }
            if (!built)
            {
                why = "the chain of " + Describe(leaf) + " to " + anchor.Subject + " did not verify" + StatusText(chain.ChainStatus);
                return false;
            }
            why = null;
            return true;
        }

        /// <summary>True when the certificate may be used by a TLS server: no extended key usage extension, or
        /// one listing serverAuth (or anyExtendedKeyUsage).</summary>
        public static bool IsServerCertificate(X509Certificate2 leaf, out string why)
        {
            foreach (X509Extension ext in leaf.Extensions)
            {
                if (ext.Oid == null || ext.Oid.Value != "2.5.29.37") continue;
                X509EnhancedKeyUsageExtension eku = new X509EnhancedKeyUsageExtension(ext, ext.Critical);
                List<string> seen = new List<string>();
                foreach (Oid u in eku.EnhancedKeyUsages)
                {
                    if (u.Value == "1.3.6.1.5.5.7.3.1" || u.Value == "2.5.29.37.0")
                    {
                        why = null;
                        return true;
                    }
                    seen.Add(u.Value);
                }
                why = "the server's certificate " + Describe(leaf) + " is not for TLS servers (extended key usage " +
                      string.Join(", ", seen.ToArray()) + ", no serverAuth 1.3.6.1.5.5.7.3.1)";
                return false;
            }
            why = null;
            return true;
        }

        /// <summary>True when <paramref name="serverName"/> (a DNS name or an IP address) is one of the
        /// certificate's subjectAltName entries. DNS names compare case-insensitively, a wildcard only as the
        /// whole leftmost label (<c>*.example.org</c> matches <c>a.example.org</c>, not <c>example.org</c> nor
        /// <c>a.b.example.org</c>); an IP address matches an IP entry byte for byte. The subject CN is ignored.</summary>
        public static bool MatchesName(X509Certificate2 cert, string serverName, out string why)
        {
            List<string> dns;
            List<byte[]> ips;
            if (!SubjectAltNames(cert, out dns, out ips))
            {
                why = "the server's certificate " + Describe(cert) + " has no subjectAltName, so it names no server " +
                      "(the subject CN is not used); it cannot be checked against \"" + serverName + "\"";
                return false;
            }
            System.Net.IPAddress ip;
            string name = serverName.Trim();
            if (name.StartsWith("[", StringComparison.Ordinal) && name.EndsWith("]", StringComparison.Ordinal))
                name = name.Substring(1, name.Length - 2);
            if (LooksLikeIp(name) && System.Net.IPAddress.TryParse(name, out ip))
            {
                byte[] want = ip.GetAddressBytes();
                foreach (byte[] have in ips)
                    if (SameBytes(want, have))
                    {
                        why = null;
                        return true;
                    }
            }
            else
            {
                string want = name.TrimEnd('.').ToLowerInvariant();
                foreach (string d in dns)
                    if (DnsMatches(d.TrimEnd('.').ToLowerInvariant(), want))
                    {
                        why = null;
                        return true;
                    }
            }
            why = "the server's certificate " + Describe(cert) + " is for " + NamesText(dns, ips) + ", not \"" + serverName +
                  "\" (set TlsOptions.ServerName to a name it carries, or connect by that name)";
            return false;
        }

        static bool LooksLikeIp(string name)
        {
            // IPAddress.TryParse also takes "1" or "0x7f.1"; only dotted quads and IPv6 count as addresses here.
            if (name.IndexOf(':') >= 0) return true;
            string[] parts = name.Split('.');
            if (parts.Length != 4) return false;
            foreach (string p in parts)
            {
                if (p.Length == 0 || p.Length > 3) return false;
                foreach (char c in p)
                    if (c < '0' || c > '9') return false;
            }
            return true;
        }

        static bool DnsMatches(string pattern, string name)
        {
            if (pattern.Length == 0 || name.Length == 0) return false;
            if (!pattern.StartsWith("*.", StringComparison.Ordinal)) return pattern == name;
            string suffix = pattern.Substring(1); // ".example.org"
            if (suffix.IndexOf('.', 1) < 0) return false; // "*.org": too broad
            int dot = name.IndexOf('.');
            return dot > 0 && name.Substring(dot) == suffix;
        }

        /// <summary>The DNS names and IP addresses of the certificate's subjectAltName extension (2.5.29.17),
        /// parsed from its DER (the text form differs between runtimes). False when it has none.</summary>
        public static bool SubjectAltNames(X509Certificate2 cert, out List<string> dns, out List<byte[]> ips)
        {
            dns = new List<string>();
            ips = new List<byte[]>();
            bool found = false;
            foreach (X509Extension ext in cert.Extensions)
            {
                if (ext.Oid == null || ext.Oid.Value != "2.5.29.17") continue;
                found = true;
                byte[] d = ext.RawData;
                int i = 0;
                int tag, len;
                if (!ReadTagLength(d, ref i, out tag, out len) || tag != 0x30) continue;
                int end = i + len;
                while (i < end)
                {
                    if (!ReadTagLength(d, ref i, out tag, out len) || i + len > end) break;
                    if (tag == 0x82) dns.Add(Encoding.ASCII.GetString(d, i, len)); // [2] dNSName, IA5String
                    else if (tag == 0x87) // [7] iPAddress, OCTET STRING of 4 or 16 bytes
                    {
                        byte[] a = new byte[len];
                        Array.Copy(d, i, a, 0, len);
                        ips.Add(a);
                    }
                    i += len;
                }
            }
            return found;
        }

        static bool ReadTagLength(byte[] d, ref int i, out int tag, out int len)
        {
            tag = 0;
            len = 0;
            if (i + 2 > d.Length) return false;
            tag = d[i++];
            int first = d[i++];
            if (first < 0x80)
            {
                len = first;
            }
            else
            {
                int n = first & 0x7f;
                if (n == 0 || n > 3 || i + n > d.Length) return false;
                for (int k = 0; k < n; k++) len = (len << 8) | d[i++];
            }
            return i + len <= d.Length;
        }

        static string NamesText(List<string> dns, List<byte[]> ips)
        {
            List<string> all = new List<string>();
            foreach (string d in dns) all.Add("DNS:" + d);
            foreach (byte[] a in ips)
            {
                try { all.Add("IP:" + new System.Net.IPAddress(a)); }
                catch (ArgumentException) { all.Add("IP:?"); }
            }
            return all.Count == 0 ? "no DNS name or IP address" : string.Join(", ", all.ToArray());
        }

        internal static bool SameBytes(byte[] a, byte[] b)
        {
            if (a == null || b == null || a.Length != b.Length) return false;
            for (int i = 0; i < a.Length; i++)
                if (a[i] != b[i]) return false;
            return true;
        }

        internal static string Describe(X509Certificate2 c)
        {
            return "\"" + c.Subject + "\" (issued by \"" + c.Issuer + "\")";
        }

        static string Subjects(X509Certificate2Collection cas)
        {
            List<string> s = new List<string>();
            foreach (X509Certificate2 c in cas) s.Add("\"" + c.Subject + "\"");
            return string.Join(", ", s.ToArray());
        }

        static string Info(X509ChainStatus st)
        {
            string t = st.StatusInformation == null ? "" : st.StatusInformation.Trim();
            return t.Length > 0 && t != st.Status.ToString() ? " (" + t + ")" : "";
        }

        internal static string StatusText(X509ChainStatus[] sts)
        {
            if (sts == null || sts.Length == 0) return "";
            List<string> s = new List<string>();
            foreach (X509ChainStatus st in sts) s.Add(st.Status + Info(st));
            return " (" + string.Join("; ", s.ToArray()) + ")";
        }
    }
}
